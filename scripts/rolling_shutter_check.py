#!/usr/bin/env python3
"""How much a rolling shutter changes a point source's flows (docs/model.md).

    python3 scripts/rolling_shutter_check.py

Row i of frame k is read at t_k + i tau / H. A point source is imaged where its own row's time
puts it: v_k solves v_k = v(t_k + tau v_k / H) (fixed-point iteration). The flows of those
images are compared with a global shutter's flows over the same start times, for smooth motion
(8 sinusoids of 1-60 Hz, 0.5-3 px, seed 1) at 1000 fps with tau = 1 / fps and H = 512.
Prints the largest |dv| per frame, the rms change as a fraction of the rms flow, and how well the
first-order term (the motion over an extra fps tau dv / H of a frame) predicts the change.
"""
import math, random


def main():
    random.seed(1)
    rows, fps = 512, 1000.0
    tau = 1 / fps
    comps = [(random.uniform(1, 60), random.uniform(0.5, 3), random.uniform(0, 6.28)) for _ in range(8)]

    def v(t):
        return 256 + sum(a * math.sin(2 * math.pi * f * t + p) for f, a, p in comps)

    def u(t):
        return 512 + sum(a * math.cos(2 * math.pi * f * t + p) for f, a, p in comps)

    def velocity(x, t, h=1e-7):
        return (x(t + h) - x(t - h)) / (2 * h)

    def row_time(k):
        t = k / fps
        vk = v(t)
        for _ in range(50):
            vk = v(t + tau * vk / rows)
        return t + tau * vk / rows

    worst_residual, change2, flow2, largest_dv = 0.0, 0.0, 0.0, 0.0
    for k in range(3000):
        a, b = row_time(k), row_time(k + 1)
        largest_dv = max(largest_dv, abs(v(a + 1 / fps) - v(a)))
        for x in (u, v):
            rolling, glob = x(b) - x(a), x(a + 1 / fps) - x(a)
            first_order = velocity(x, a + 1 / fps) * tau * (v(b) - v(a)) / rows
            change = rolling - glob
            worst_residual = max(worst_residual, abs(change - first_order) / (abs(change) + 1e-12))
            change2 += change ** 2
            flow2 += glob ** 2
    print("largest |dv| %.2f px per frame; rms change %.3f %% of the rms flow; first-order term "
          "within %.0f %% of the change" % (largest_dv, 100 * math.sqrt(change2 / flow2), 100 * worst_residual))


if __name__ == "__main__":
    main()
