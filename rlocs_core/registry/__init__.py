"""Plugins: discovery through pluggy entry points, the components a recipe names, weights,
devices and digests.
"""
