"""Verification checks shared by ``adaptarm verify`` and the tests."""

from .checks import Check, run_verification

__all__ = ["Check", "run_verification"]
