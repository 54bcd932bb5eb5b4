"""The `rlocs` command: argument parsing and one module per group of commands.
"""
