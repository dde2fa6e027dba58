"""Figures in the paper's style, one module per subject; PNG files a person can open."""
