"""How work runs: the executor (serial, threads, Ray), the resumable journal, atomic outputs.
"""
