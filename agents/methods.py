"""Imports every method module so that `agents.base.METHODS` is filled."""
import importlib

_MODULES = ("icm", "disagreement", "rnd", "apt", "proto", "smm", "diayn", "aps")
for _m in _MODULES:
    try:
        importlib.import_module(f"agents.{_m}")
    except ModuleNotFoundError as e:  # a method not written yet
        if e.name != f"agents.{_m}":
            raise
