"""casmbs: structural optimization of flexible multibody systems on CasADi."""
__version__ = "0.1.0"
