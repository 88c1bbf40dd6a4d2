#!/usr/bin/env python3
"""The peers on ball_12bit: the same ROI as docs/measure.md (x 96..255, y 16..239), per pair.
Usage: python peer_ball.py tests/data/photron/ball_12bit.mraw"""
import sys
import cv2
import numpy as np
from skimage.registration import phase_cross_correlation

raw = np.fromfile(sys.argv[1], np.uint8).reshape(15, -1, 3).astype(np.uint16)
p0 = (raw[..., 0] << 4) | (raw[..., 1] >> 4)
p1 = ((raw[..., 1] & 15) << 8) | raw[..., 2]
frames = np.stack([p0, p1], -1).reshape(15, 384, 384).astype(np.float64)
roi = frames[:, 16:240, 96:256]
cv2.setNumThreads(1)
for name, fn in {
    "skimage_u100 (phase)": lambda a, b: -phase_cross_correlation(a, b, upsample_factor=100)[0][::-1],
    "skimage_cc_u100": lambda a, b: -phase_cross_correlation(a, b, upsample_factor=100, normalization=None)[0][::-1],
    "cv2_phaseCorrelate hann": lambda a, b: np.array(cv2.phaseCorrelate(a, b, cv2.createHanningWindow(a.shape[::-1], cv2.CV_64F))[0]),
    "cv2_phaseCorrelate": lambda a, b: np.array(cv2.phaseCorrelate(a, b)[0]),
}.items():
    est = np.array([fn(roi[t], roi[t + 1]) for t in range(14)])
    print(f"{name:24} dv mean {est[:, 1].mean():.3f} std {est[:, 1].std(ddof=1):.3f}  du mean {est[:, 0].mean():.3f}")
