"""Viewpoint hypotheses in free airspace (:mod:`.sampling`), what each one sees
(:mod:`.visibility`: ray casting against the proxy, GSD and angle limits, look-at) and how well
(:mod:`.heuristics`, paper §3.4: distance for the GSD, incidence angle)."""
