"""Sub-commands of the `stopy` command line, one module each with a `register(subparsers)`."""
