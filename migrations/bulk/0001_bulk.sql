-- The bulk database, beside the jobs database (`<db>` -> `<db stem>.bulk.db`): what is big
-- (results, and sweeps' points while they run), kept out of the jobs file because SQLite has
-- one writer per file: writing a sweep's 8 MB result or thousands of points a second there
-- would hold the lock that submissions and heartbeats need.

-- Results of succeeded jobs. A result is committed here before the job is marked succeeded
-- in the jobs database; a run that dies between the two is re-run and writes the same bytes.
CREATE TABLE results (
    job_id  TEXT PRIMARY KEY,          -- jobs.id in the jobs database
    result  TEXT NOT NULL
) WITHOUT ROWID;

-- A sweep's finished points, written while it runs so that its partial results can be read
-- and a run after a restart computes only the points still missing.
CREATE TABLE sweep_points (
    job_id       TEXT NOT NULL,      -- jobs.id in the jobs database
    point_index  INTEGER NOT NULL,
    -- The run (jobs.attempts at the time) that computed the point: a resumed sweep shows
    -- which points it took over from an earlier run.
    attempt      INTEGER NOT NULL,
    result       TEXT NOT NULL,      -- the point's JSON, as in the sweep result's `points`
    PRIMARY KEY (job_id, point_index)
) WITHOUT ROWID;
