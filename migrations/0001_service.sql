-- The job service's schema. Times are Unix milliseconds (INTEGER): they sort and compare
-- cheaply, and the API renders them as RFC 3339.

-- Uploaded measured data. The server owns the files: `path` is a file it wrote itself under
-- its data directory, never a path a client named.
CREATE TABLE datasets (
    id          TEXT PRIMARY KEY,
    format      TEXT NOT NULL CHECK (format IN ('csv', 'npy', 'photron')),
    filename    TEXT NOT NULL,           -- the client's name of the main file, for display only
    bytes       INTEGER NOT NULL,
    path        TEXT NOT NULL,           -- the main file (.csv, .npy, or .cih/.cihx beside its .mraw)
    details     TEXT NOT NULL,           -- JSON: what the upload check learned (rows, shape, ...)
    created_at  INTEGER NOT NULL
);

-- One row per submitted job. `seq` orders jobs by submission and is the pagination key; `id`
-- is the opaque public name.
CREATE TABLE jobs (
    seq               INTEGER PRIMARY KEY AUTOINCREMENT,
    id                TEXT NOT NULL UNIQUE,
    kind              TEXT NOT NULL,
    spec              TEXT NOT NULL,      -- the spec JSON as submitted (already validated)
    status            TEXT NOT NULL DEFAULT 'queued'
                      CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    progress          REAL NOT NULL DEFAULT 0,
    -- Claims so far. A claim increments it in the same statement that takes the lease, and
    -- every later write of that run is fenced by (id, attempts): a worker whose lease expired
    -- and whose job was claimed again cannot overwrite the newer run.
    attempts          INTEGER NOT NULL DEFAULT 0,
    lease_until       INTEGER,            -- a running job whose lease passed is re-queued
    cancel_requested  INTEGER NOT NULL DEFAULT 0,
    error_code        TEXT,
    error_message     TEXT,
    error_field       TEXT,
    created_at        INTEGER NOT NULL,
    started_at        INTEGER,
    finished_at       INTEGER,
    -- Key figures copied out of the result so lists can filter and sort by them.
    kl_nats           REAL,
    du_variance_px2   REAL,
    dv_variance_px2   REAL,
    p_exceed_1px      REAL,
    -- Last, so scans that do not read it skip its overflow pages.
    result            TEXT
);

-- The claim looks for the oldest queued job; lists filter by status and kind.
CREATE INDEX jobs_status_seq ON jobs (status, seq);
CREATE INDEX jobs_kind_seq ON jobs (kind, seq);
CREATE INDEX jobs_created ON jobs (created_at);

-- Which datasets a job reads: a dataset an unfinished job needs cannot be deleted.
CREATE TABLE job_datasets (
    job_id      TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    dataset_id  TEXT NOT NULL REFERENCES datasets (id) ON DELETE CASCADE,
    PRIMARY KEY (job_id, dataset_id)
);
CREATE INDEX job_datasets_dataset ON job_datasets (dataset_id);
