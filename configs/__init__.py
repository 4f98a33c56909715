"""The configuration files that ship with camnet (this folder holds no code).

In the repository this folder is ``configs/``; pyproject.toml installs it as the package ``camnet.configs``
(as ``drivers/`` installs as ``camnet.drivers``), so a wheel carries the same files. camnet reads them
through ``camnet.packaged``; ``camnet configs list`` shows where they are installed and ``camnet configs
copy`` copies one out to edit.
"""
