"""Small numerics shared by the solves: linear algebra written out (:mod:`.linalg`), the median
of a frame's values (:mod:`.median`), robust losses (:mod:`.robust`), Levenberg-Marquardt
(:mod:`.levenberg_marquardt`) and derivatives at a minimum (:mod:`.implicit`)."""
