"""Map products from a single spectrogram: invert, score against the truth, draw.

May import :mod:`workers` only.
"""
from .report import draw_map_products, truth_metrics
from .spectrogram import invert_spectrogram_product

__all__ = ["draw_map_products", "invert_spectrogram_product", "truth_metrics"]
