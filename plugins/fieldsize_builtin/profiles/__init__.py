"""The built-in profiles, package data read with importlib.resources.

The distribution registers this package in the `fieldsize.profiles` entry-point group, the way a
third-party package contributes profiles. `profiles/` at the repository root links here.
"""
