"""smartweldd: kinesthetic weld-seam teaching for the ABB GoFa."""
__version__ = "0.1.0"
