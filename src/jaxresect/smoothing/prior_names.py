"""The motion priors' names, without JAX (the command line's ``--help`` reads them)."""

PRIOR_NAMES = ("random-walk", "constant-velocity", "constant-acceleration", "oscillator")
"""The names :func:`jaxresect.priors.prior_from_name` accepts (the CLI's ``--smooth`` choices)."""

SMOOTH_CHOICES = ("auto", "none", *PRIOR_NAMES)
"""The command line's ``--smooth`` choices: the default prior, none, or a prior's name."""
