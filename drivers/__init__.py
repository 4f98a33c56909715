"""camnet.drivers — hardware boundaries (cameras, PTZ heads), chosen by URL and imported lazily.

This folder is the repository's top-level ``drivers/``; it installs as ``camnet.drivers``
(see ``[tool.setuptools] package-dir`` in pyproject.toml).
"""
