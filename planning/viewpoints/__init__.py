"""Viewpoint hypotheses in free airspace (:mod:`.sampling`) and what each one sees
(:mod:`.visibility`: ray casting against the proxy, GSD and angle limits)."""
