"""Process-level helpers every layer may use: the cache folder (``paths``), thread and
allocator settings (``threads``) and atomic, checked file writing (``fileio``).

Imports only :mod:`avskit.errors` and the standard library.
"""
