"""d2coplan: learned decentralized multi-robot coverage planning (D2CoPlan)."""

__version__ = "0.1.0"
