#!/usr/bin/env python3
"""Cramer-Rao bound of a body resonance's parameters from one flow record (the Whittle model of
src/audit/body_resonance.rs).

    python benches/resonance_crlb.py   # needs numpy (the peer venv of benches/peer.sh)

The flow periodogram's expectation is S_k = c B + s G_k(f0, zeta): a white background of sd
`noise` px/frame (B = noise^2) plus the resonance's AR(2) flow gain scaled to 0.2 px/frame of
flow rms, over the fit's window (0.4 Hz to 6 Hz above f0 + 1 Hz) of a 5 s, 1000 fps record.
Whittle Fisher information F_ij = sum_k dS_k/dp_i dS_k/dp_j / S_k^2 over (f0, zeta, s, c); the
bound is sqrt(diag(F^-1)). No unbiased estimator does better on average.
"""
import numpy as np

FPS, T = 1000.0, 5.0


def ar2(f0, z):
    w = 2 * np.pi * f0 / FPS
    r, th = np.exp(-z * w), w * np.sqrt(1 - z * z)
    return 2 * r * np.cos(th), -r * r


def gain(f, f0, z):
    a1, a2 = ar2(f0, z)
    w = 2 * np.pi * f / FPS
    re = 1 - a1 * np.cos(w) - a2 * np.cos(2 * w)
    im = a1 * np.sin(w) + a2 * np.sin(2 * w)
    return (2 - 2 * np.cos(w)) / (re * re + im * im)


def stationary_gain(a1, a2):
    return (1 - a2) / ((1 + a2) * ((1 - a2) ** 2 - a1 * a1))


print("f0 Hz  zeta  noise px | rel sd f0  rel sd zeta  rel sd s")
for f0 in [1.5, 2.0, 3.0, 5.0]:
    for z in [0.2, 0.3, 0.4]:
        for noise in [0.35, 0.1]:
            fr = np.arange(1, int((f0 + 7.0) * T) + 1) / T
            fr = fr[fr >= 0.4]
            a1, a2 = ar2(f0, z)
            flow_per_pos = np.sqrt(2 * (1 - a1 / (1 - a2)))
            rms = 0.2 / flow_per_pos
            s = rms**2 / stationary_gain(a1, a2)
            p0 = np.array([f0, z, s, 1.0])

            def model(p):
                return p[3] * noise**2 + p[2] * gain(fr, p[0], p[1])

            jac = []
            for i in range(4):
                h = p0[i] * 1e-5
                up, dn = p0.copy(), p0.copy()
                up[i] += h
                dn[i] -= h
                jac.append((model(up) - model(dn)) / (2 * h))
            m = model(p0)
            fisher = np.array([[np.sum(jac[i] * jac[j] / m**2) for j in range(4)] for i in range(4)])
            sd = np.sqrt(np.diag(np.linalg.inv(fisher)))
            print(f"{f0:5.1f} {z:5.2f} {noise:6.2f}   | {sd[0] / f0:8.3f} {sd[1] / z:11.3f} {sd[2] / s:9.3f}")
