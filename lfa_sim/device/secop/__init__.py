"""SECoP: the node, sans-I/O (:mod:`.node`), and its TCP shell (:mod:`.shell`)."""
