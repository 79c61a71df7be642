"""One module per ``jaxresect`` subcommand; each defines ``register(subparsers)``."""
