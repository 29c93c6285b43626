"""Numerical building blocks shared by physics, analysis and the sensitivity sweep.

A leaf package: it imports nothing from xh-dae, so that every layer (``physics/`` finding the
rod-load reversal, ``analysis/`` finding jump angles and contact events, the sensitivity sweep
differentiating them) uses the same root finders without importing each other.

``roots``      vectorised bracketing root refinement (Illinois regula falsi)
``crossings``  zero crossings of sampled signals: every zero of the cubic Hermite interpolant of
               (f, ḟ), and sign changes of f alone on its local four-point cubic
"""

from .crossings import hermite_interpolant, hermite_zeros, sign_changes
from .roots import refine_brackets

__all__ = ["hermite_interpolant", "hermite_zeros", "refine_brackets", "sign_changes"]
