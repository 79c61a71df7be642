"""How jaxresect runs: JAX's process settings (:mod:`.config`), how its programs are compiled
(:mod:`.compile`) and kept between processes (:mod:`.exported`), the host decisions of a solve
(:mod:`.decisions`), progress (:mod:`.progress`) and the checks at the public boundary
(:mod:`.validate`)."""
