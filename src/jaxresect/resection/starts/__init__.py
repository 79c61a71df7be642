"""Closed-form starts of one frame's adjustment: the DLT (:mod:`.dlt`), EPnP (:mod:`.epnp`), both
IPPE poses of a plane (:mod:`.ippe`), the frame's candidates and their costs
(:mod:`.candidates`), and the rotation search over SO(3) where every closed form fails
(:mod:`.rotation_search`)."""
