"""Sets: zonotopes (Lemma 2.1), the mRPI outer approximation of (6a), and exact
membership of many points in a zonotope."""
from fdsim.sets.zonotope import Zonotope

__all__ = ["Zonotope"]
