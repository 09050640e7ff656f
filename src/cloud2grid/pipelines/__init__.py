"""Pipelines that tie inputs, methods and outputs together (file / bag in, map files out)."""
