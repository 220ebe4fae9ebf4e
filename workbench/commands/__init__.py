"""Subcommands of ``uuvwb`` (one module each, with ``register(subparsers)``)."""
