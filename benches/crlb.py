#!/usr/bin/env python3
"""Cramer-Rao bound of the per-axis shift between two frames of the peer benchmark's scenes.

    python benches/crlb.py   # needs numpy and scipy (the peer venv of benches/peer.sh)

Both frames are noisy (read 1 DN, shot variance 0.05 x signal, quantisation 1/12 DN^2), the
scene is rendered by ../shared/bench/poc_peer.py; the Fisher information of the shift along u
is sum (ds/du)^2 / (2 var) (each frame's noise counted once), the bound its inverse square root.
No unbiased estimator does better on average.
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "shared", "bench"))
import poc_peer as pp  # noqa: E402

rng = np.random.default_rng(0)
for kind, h, w in [("blob", 32, 32), ("blob", 512, 1024), ("array", 64, 64), ("array", 512, 1024)]:
    sc = pp.Scene(kind, h, w, rng)
    x0, y0 = 0.5 * (w - 1) + 0.23, 0.5 * (h - 1) - 0.17
    sc.scale = pp.PEAK_DN / sc.render(x0, y0).max()
    s = sc.render(x0, y0)
    e = 1e-4
    ds = (sc.render(x0 + e, y0) - sc.render(x0 - e, y0)) / (2 * e)
    var = pp.READ_DN**2 + pp.SHOT_K * np.maximum(s, 0) + 1 / 12
    print(f"{kind:5} {h}x{w}: CRLB {1 / np.sqrt(np.sum(ds**2 / (2 * var))):.4f} px per axis")
