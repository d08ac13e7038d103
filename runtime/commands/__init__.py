"""The command line: `nullimpact` subcommands and the benchmark."""
