"""Figures (matplotlib, Agg backend). Kept apart from the physics kernels."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
