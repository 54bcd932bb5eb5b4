"""Localization errors, recall at thresholds, and the paper's table rows.
"""
