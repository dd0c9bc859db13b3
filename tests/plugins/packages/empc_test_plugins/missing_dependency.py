"""A plugin whose spec module imports a package that is not installed."""

from __future__ import annotations

import empc_package_that_is_not_installed  # noqa: F401

plugin = None
