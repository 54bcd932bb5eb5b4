"""Recipes: the pydantic models of every stage's settings, `extends:` and `--set`, the shipped
catalogue, validation messages. Imports neither the registry nor pluggy.
"""
