#!/usr/bin/env python3
"""Spectra of the comma2k19 IMU log against time and against distance driven (docs/real_data.md).

    python3 scripts/imu_spectra.py IMU_CSV CAN_SPEED_CSV

Prints, for the roll, pitch and yaw rates:
- the rate's sd, and the angle's rms after a 1 s running mean is removed (the trapezoid of the
  mean-free rate);
- the share of the rate's power in bands of hertz (Welch, 512 samples, Hann, half overlap).

And for the pitch rate and the vertical specific force (acc_down), over the whole drive and each
half, the local minima of the spectrum against distance (the log resampled every 0.1 m along
the CAN speed's distance, Welch over 512 samples = 51.2 m): a bin that is the lowest of its
five and below 0.4 of the mean of the bins 3-4 away, over 0.15-1.6 cycles per metre. A feature
of the road's geometry stays at the same cycles per metre whatever the speed; the car's own
dynamics stay at the same hertz. A wheelbase L puts nulls into the pitch's road input at n / L
cycles per metre (front and rear wheels meet the same bump L apart) and into the heave's at
(n + 1/2) / L. Pure Python (no NumPy), a few seconds.
"""
import argparse, bisect, cmath, csv, math


def read(path, cols):
    with open(path) as fh:
        return [[float(row[c]) for c in cols] for row in csv.DictReader(fh)]


def fft(x):
    n = len(x)
    if n == 1:
        return list(x)
    even, odd = fft(x[0::2]), fft(x[1::2])
    tw = [cmath.exp(-2j * math.pi * k / n) * odd[k] for k in range(n // 2)]
    return [even[k] + tw[k] for k in range(n // 2)] + [even[k] - tw[k] for k in range(n // 2)]


def welch(x, n=512):
    """One-sided Welch periodogram (unnormalised: only ratios are used), with its segment count."""
    m = sum(x) / len(x)
    x = [v - m for v in x]
    w = [0.5 - 0.5 * math.cos(2 * math.pi * i / n) for i in range(n)]
    p, count = [0.0] * (n // 2), 0
    for start in range(0, len(x) - n + 1, n // 2):
        spec = fft([x[start + i] * w[i] for i in range(n)])
        for k in range(n // 2):
            p[k] += abs(spec[k]) ** 2
        count += 1
    return [v / count for v in p], count


def minima(p, bin_width, lo=0.15, hi=1.6):
    out = []
    for k in range(4, len(p) - 4):
        if not lo < k * bin_width < hi:
            continue
        around = sum(p[k + d] for d in (-4, -3, 3, 4)) / 4
        if p[k] == min(p[k - 2:k + 3]) and p[k] < 0.4 * around:
            out.append((k * bin_width, p[k] / around))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("imu"); ap.add_argument("speed")
    a = ap.parse_args()
    cols = ["t_boot_s", "gyro_fwd_rad_s", "gyro_right_rad_s", "gyro_down_rad_s", "acc_down_m_s2"]
    imu = read(a.imu, cols)
    t = [r[0] for r in imu]
    rate_hz = (len(t) - 1) / (t[-1] - t[0])

    names = {1: "roll (gyro_fwd)", 2: "pitch (gyro_right)", 3: "yaw (gyro_down)"}
    bands = [(0, 0.5), (0.5, 1), (1, 2), (2, 4), (4, 8), (8, 16), (16, rate_hz / 2)]
    window = int(round(rate_hz))
    for c, name in names.items():
        x = [r[c] for r in imu]
        m = sum(x) / len(x)
        sd = math.sqrt(sum((v - m) ** 2 for v in x) / len(x))
        angle = [0.0]
        for i in range(1, len(x)):
            angle.append(angle[-1] + 0.5 * (x[i] + x[i - 1] - 2 * m) * (t[i] - t[i - 1]))
        resid = []
        for i in range(len(angle)):
            part = angle[max(0, i - window // 2):i + window // 2]
            resid.append(angle[i] - sum(part) / len(part))
        rms = math.sqrt(sum(v * v for v in resid) / len(resid))
        p, _ = welch(x)
        df = rate_hz / 512
        total = sum(p[1:])
        share = " ".join("%g-%g Hz %.2f" % (lo, hi, sum(p[k] for k in range(1, len(p)) if lo <= k * df < hi) / total)
                         for lo, hi in bands)
        print("%s: rate sd %.4f rad/s, angle rms %.2f mrad (1 s mean removed); power: %s"
              % (name, sd, 1e3 * rms, share))

    can = read(a.speed, ["t_boot_s", "speed_m_s"])
    tc, vc = [r[0] for r in can], [r[1] for r in can]

    def speed(ts):
        j = min(max(bisect.bisect_left(tc, ts), 1), len(tc) - 1)
        w = (ts - tc[j - 1]) / (tc[j] - tc[j - 1])
        return vc[j - 1] + w * (vc[j] - vc[j - 1])

    s = [0.0]
    for i in range(1, len(t)):
        s.append(s[-1] + 0.5 * (speed(t[i]) + speed(t[i - 1])) * (t[i] - t[i - 1]))
    step_m = 0.1

    def along_road(x, lo, hi):
        out, j, d = [], 1, lo
        while d < hi:
            while s[j] < d:
                j += 1
            w = (d - s[j - 1]) / (s[j] - s[j - 1])
            out.append(x[j - 1] + w * (x[j] - x[j - 1]))
            d += step_m
        return out

    print("distance driven %.0f m; spectral minima against distance (cycles/m, depth):" % s[-1])
    for c, name in [(2, "pitch rate"), (4, "acc_down")]:
        x = [r[c] for r in imu]
        for lo, hi in [(0, s[-1]), (0, s[-1] / 2), (s[-1] / 2, s[-1])]:
            p, count = welch(along_road(x, lo, hi))
            found = " ".join("%.3f (x%.2f)" % m for m in minima(p, 1 / (512 * step_m)))
            print("  %s, %.0f-%.0f m (%d segments): %s" % (name, lo, hi, count, found))


if __name__ == "__main__":
    main()
