"""What is made of episode records: metrics SR / APL / SPL (``metrics``), the summary
tables (``tables``), figures (``plots``), episode pictures and GIFs (``viz``) and the AVDB
submission scorer (``score``).

Imports :mod:`avskit.run` and everything below it; nothing above.
"""
