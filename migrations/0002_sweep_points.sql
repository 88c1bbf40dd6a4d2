-- A sweep's finished points, written while it runs, so that its partial results can be read
-- and a run after a restart computes only the points still missing.
CREATE TABLE sweep_points (
    job_id       TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    point_index  INTEGER NOT NULL,
    -- The run (jobs.attempts at the time) that computed the point: a resumed sweep shows
    -- which points it took over from an earlier run.
    attempt      INTEGER NOT NULL,
    result       TEXT NOT NULL,      -- the point's JSON, as in the sweep result's `points`
    PRIMARY KEY (job_id, point_index)
) WITHOUT ROWID;

-- Per-point progress of a sweep for status reads: one small row per sweep, kept beside the
-- job (not in it, where it would sit behind the overflowing `result`). Written when a run
-- starts and with every batch of points, in the same transaction as the batch.
CREATE TABLE sweep_progress (
    job_id        TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    points_total  INTEGER NOT NULL,
    points_done   INTEGER NOT NULL
) WITHOUT ROWID;
