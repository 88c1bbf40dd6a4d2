-- A sweep's result keeps everything but its `points`, which are already in sweep_points:
-- writing them a second time at the end (megabytes at once) made every other write on the
-- disk wait for that flush. Reading the result splices the stored points back in.
ALTER TABLE results ADD COLUMN points_from_sweep_points INTEGER NOT NULL DEFAULT 0;
