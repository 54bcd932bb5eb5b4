"""The map: its model in memory, its storage on disk (kapture + `rlocs/`), and its local
features read on demand.
"""
