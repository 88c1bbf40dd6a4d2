-- The points database, beside the jobs database (`<db>` -> `<db stem>.points.db`): a sweep's
-- finished points, written while it runs so that its partial results can be read and a run
-- after a restart computes only the points still missing.
--
-- A file of its own because SQLite has one writer per file: a big sweep stores thousands of
-- points a second, and in the jobs file those writes would hold the lock that submissions
-- need. It is written with synchronous=NORMAL: a point lost to a power cut is recomputed
-- (points are deterministic), while a job accepted with 202 must never be lost (FULL there).
CREATE TABLE sweep_points (
    job_id       TEXT NOT NULL,      -- jobs.id in the jobs database
    point_index  INTEGER NOT NULL,
    -- The run (jobs.attempts at the time) that computed the point: a resumed sweep shows
    -- which points it took over from an earlier run.
    attempt      INTEGER NOT NULL,
    result       TEXT NOT NULL,      -- the point's JSON, as in the sweep result's `points`
    PRIMARY KEY (job_id, point_index)
) WITHOUT ROWID;
