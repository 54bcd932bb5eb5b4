"""Kapture sessions and images, each failure named.
"""
