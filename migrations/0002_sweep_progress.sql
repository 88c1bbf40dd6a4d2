-- Per-point progress of a sweep for status reads: one small row per sweep, kept beside the
-- job (not in it, where it would sit behind the overflowing `result`). Written when a run
-- starts and after every batch of points stored in the points database
-- (migrations/points/).
CREATE TABLE sweep_progress (
    job_id        TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    points_total  INTEGER NOT NULL,
    points_done   INTEGER NOT NULL
) WITHOUT ROWID;

-- From this version on results are written to the bulk database (`<db stem>.bulk.db`,
-- migrations/bulk/), out of this file's write lock; `jobs.result` stays NULL.
