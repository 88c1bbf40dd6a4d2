#!/usr/bin/env python3
"""Derives a camera flow series (CSV frame,du,dv,t_s,speed_kmh) from the comma2k19 IMU log.

    python3 scripts/imu_to_flows.py IMU_CSV CAN_SPEED_CSV OUT_CSV [--start-s 30] [--seconds 5]
        [--fps 1000] [--f-px 3500]

Method (docs/real_data.md):
- The device frame is [forward, right, down]; gyro_right is the pitch rate (+ nose up), gyro_down
  the yaw rate (+ turning right). The Android-calibrated gyro is used as logged (no filtering,
  no mean removed: a steady turn is real motion).
- Angles: trapezoidal integration of the rates at the IMU's 104.4 Hz.
- Resampling: the angles are interpolated linearly at t0 + k / fps, k = 0..N (N = seconds x fps),
  so each flow is f_px x rate x (1 / fps) within an IMU interval; content above the IMU's
  Nyquist frequency (52 Hz) is absent.
- Projection (occsim's image convention, u right, v down, small angles): a camera turning right
  sees a fixed light move left, du = -f_px d(yaw); a nose-up pitch moves it down, dv = +f_px
  d(pitch). f_px = 3500 is the paper's camera (35 mm lens, 10 um pixels), as if it rode in
  the comma car. The mean CAN speed of the window is printed for the scenario's speed_kmh.
- Speed: the CAN speed (about 83 Hz) interpolated linearly at each pair's mid time, km/h: the
  `speed_kmh` column, with which the audit drives its simulations at the measured speed and
  tests how the motion grows with it (`speed_amplitude`). The audit refuses a speed of 0 (the
  road model has no meaning at rest): cut a stop out of the window.
- Audit such flows with "gyro": {"sample_rate_hz": 104.4, "resolution_rad_s": 0.00121} (the
  IMU's rate and LSB): occsim then measures its simulations through this same chain.
"""
import argparse, csv


def read(path, cols):
    with open(path) as fh:
        r = csv.DictReader(fh)
        return [[float(row[c]) for c in cols] for row in r]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("imu"); ap.add_argument("speed"); ap.add_argument("out")
    ap.add_argument("--start-s", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--fps", type=float, default=1000.0)
    ap.add_argument("--f-px", type=float, default=3500.0)
    a = ap.parse_args()
    imu = read(a.imu, ["t_boot_s", "gyro_right_rad_s", "gyro_down_rad_s"])
    t = [r[0] for r in imu]
    pitch, yaw = [0.0], [0.0]
    for i in range(1, len(imu)):
        dt = t[i] - t[i - 1]
        pitch.append(pitch[-1] + 0.5 * (imu[i][1] + imu[i - 1][1]) * dt)
        yaw.append(yaw[-1] + 0.5 * (imu[i][2] + imu[i - 1][2]) * dt)
    t0 = t[0] + a.start_s
    frames = int(round(a.seconds * a.fps)) + 1
    if t0 + (frames - 1) / a.fps > t[-1]:
        raise SystemExit("the window runs past the end of the log")
    j = 0
    angles = []
    for k in range(frames):
        tk = t0 + k / a.fps
        while t[j + 1] < tk:
            j += 1
        w = (tk - t[j]) / (t[j + 1] - t[j])
        angles.append((pitch[j] + w * (pitch[j + 1] - pitch[j]), yaw[j] + w * (yaw[j + 1] - yaw[j])))
    can = read(a.speed, ["t_boot_s", "speed_m_s"])
    i = 0

    def speed_at(ts):
        nonlocal i
        while i + 2 < len(can) and can[i + 1][0] < ts:
            i += 1
        (ta, va), (tb, vb) = can[i], can[i + 1]
        w = min(max((ts - ta) / (tb - ta), 0.0), 1.0)
        return va + w * (vb - va)

    with open(a.out, "w") as fh:
        fh.write("frame,du,dv,t_s,speed_kmh\n")
        for k in range(frames - 1):
            du = -a.f_px * (angles[k + 1][1] - angles[k][1])
            dv = a.f_px * (angles[k + 1][0] - angles[k][0])
            kmh = 3.6 * speed_at(t0 + (k + 0.5) / a.fps)
            fh.write("%d,%.6f,%.6f,%.6f,%.3f\n" % (k, du, dv, k / a.fps, kmh))
    speeds = [s for ts, s in can if t0 <= ts <= t0 + a.seconds]
    print("window %.1f-%.1f s after the log start: %d flows, mean speed %.2f m/s (%.1f km/h)"
          % (a.start_s, a.start_s + a.seconds, frames - 1, sum(speeds) / len(speeds), 3.6 * sum(speeds) / len(speeds)))


if __name__ == "__main__":
    main()
