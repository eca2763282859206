"""Every error a user can meet derives from MarbctlError, which the command line catches once."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import marbctl
from marbctl.errors import MarbctlError


def test_every_public_error_class_of_the_package_is_a_marbctl_error() -> None:
    found = []
    for module in pkgutil.walk_packages(marbctl.__path__, "marbctl."):
        if module.name.endswith("__main__"):
            continue
        for name, cls in inspect.getmembers(importlib.import_module(module.name), inspect.isclass):
            if (
                cls.__module__ == module.name
                and issubclass(cls, Exception)
                and not name.startswith("_")
            ):
                found.append(cls)
                assert issubclass(cls, MarbctlError), f"{module.name}.{name}"
    assert len(found) >= 20
