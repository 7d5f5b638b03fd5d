"""Where the vehicle may fly: :mod:`.model` (the planning box, obstacle buffers with unknown
kept unknown, prohibited and restricted cells) and :mod:`.home` (the take-off spot checked, or
suggested)."""
