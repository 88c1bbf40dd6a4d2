//! Jobs: submission, the claim/heartbeat/finish cycle of the workers, lists and metrics.
//!
//! Every write of a running job is fenced by `(id, attempts)`: the claim increments `attempts`
//! in the same statement that takes the lease, so a worker that lost its lease (it stalled and
//! the job was re-queued and claimed again) can never overwrite the newer run's state.

use serde::{Deserialize, Serialize};
use sqlx::{QueryBuilder, Sqlite};

use tokio::sync::{mpsc, oneshot};

use super::{now_ms, Store};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub const ALL: [JobStatus; 5] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    pub fn parse(text: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == text)
    }

    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

/// Result numbers copied into columns, so lists can filter and sort by them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct KeyFigures {
    pub kl_nats: Option<f64>,
    pub du_variance_px2: Option<f64>,
    pub dv_variance_px2: Option<f64>,
    pub p_exceed_1px: Option<f64>,
}

/// The key-figure columns, by their public names (the same as the columns).
pub const FIGURES: [&str; 4] = [
    "kl_nats",
    "du_variance_px2",
    "dv_variance_px2",
    "p_exceed_1px",
];

impl KeyFigures {
    /// Picks the figures out of a result by the contract's field names; absent ones stay NULL.
    pub fn of(result: &serde_json::Value) -> Self {
        let num = |pointer: &str| result.pointer(pointer).and_then(|v| v.as_f64());
        Self {
            kl_nats: num("/kl/kl_nats"),
            du_variance_px2: num("/stats/du/variance_px2"),
            dv_variance_px2: num("/stats/dv/variance_px2"),
            p_exceed_1px: num("/p_exceed_1px"),
        }
    }
}

/// A job as lists and status requests see it (everything but the spec and the result).
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct JobRow {
    pub seq: i64,
    pub id: String,
    pub kind: String,
    pub status: String,
    pub progress: f64,
    pub attempts: i64,
    pub cancel_requested: bool,
    pub error_code: Option<String>,
    pub error_message: Option<String>,
    pub error_field: Option<String>,
    pub created_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
    pub kl_nats: Option<f64>,
    pub du_variance_px2: Option<f64>,
    pub dv_variance_px2: Option<f64>,
    pub p_exceed_1px: Option<f64>,
    /// Sweeps, once a run started: points finished (and stored) of all.
    pub points_done: Option<i64>,
    pub points_total: Option<i64>,
}

const ROW_COLUMNS: &str = "seq, id, kind, status, progress, attempts, cancel_requested, \
    error_code, error_message, error_field, created_at, started_at, finished_at, \
    kl_nats, du_variance_px2, dv_variance_px2, p_exceed_1px, \
    (SELECT points_done FROM sweep_progress WHERE job_id = jobs.id) AS points_done, \
    (SELECT points_total FROM sweep_progress WHERE job_id = jobs.id) AS points_total";

impl JobRow {
    pub fn status(&self) -> JobStatus {
        // The CHECK constraint admits only these five.
        JobStatus::parse(&self.status).unwrap_or(JobStatus::Failed)
    }

    pub fn figure(&self, name: &str) -> Option<f64> {
        match name {
            "kl_nats" => self.kl_nats,
            "du_variance_px2" => self.du_variance_px2,
            "dv_variance_px2" => self.dv_variance_px2,
            "p_exceed_1px" => self.p_exceed_1px,
            _ => None,
        }
    }
}

pub struct NewJob<'a> {
    pub id: &'a str,
    pub kind: &'a str,
    pub spec: &'a str,
    pub datasets: &'a [String],
}

/// A job a worker has claimed: run it, then finish it fenced by `(id, attempt)`.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct Claimed {
    pub id: String,
    pub spec: String,
    #[sqlx(rename = "attempts")]
    pub attempt: i64,
}

pub enum Outcome {
    Succeeded {
        /// The result JSON; for a sweep whose points are stored (`sweep_points: Some(n)`),
        /// the result without its `points`, which are the job's `n` stored points.
        result: String,
        figures: KeyFigures,
        sweep_points: Option<usize>,
    },
    Failed {
        code: String,
        message: String,
        field: Option<String>,
    },
    Cancelled,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SortKey {
    /// Submission order (the default, newest first).
    Created,
    /// One of [`FIGURES`]; jobs without that figure are left out.
    Figure(&'static str),
}

/// Where the previous page ended: the sort value of its last job and that job's `seq`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cursor {
    Created { seq: i64 },
    Figure { value: f64, seq: i64 },
}

#[derive(Debug, Clone)]
pub struct ListFilter {
    pub status: Option<JobStatus>,
    pub kind: Option<String>,
    pub created_after_ms: Option<i64>,
    pub created_before_ms: Option<i64>,
    /// (figure column, lower bound, upper bound), both inclusive.
    pub figure_ranges: Vec<(&'static str, Option<f64>, Option<f64>)>,
    pub sort: SortKey,
    pub descending: bool,
    pub after: Option<Cursor>,
    pub limit: i64,
}

/// Per status counts and finished-job durations, for `/metrics`.
#[derive(Debug, Clone, Default)]
pub struct JobMetrics {
    pub by_status: Vec<(String, i64)>,
    /// (upper bound in seconds, jobs that took at most that long), cumulative.
    pub duration_buckets: Vec<(f64, i64)>,
    pub duration_count: i64,
    pub duration_sum_s: f64,
}

pub const DURATION_BUCKETS_S: [f64; 8] = [0.1, 0.5, 1.0, 5.0, 10.0, 60.0, 300.0, 1800.0];

impl Store {
    /// Inserts a queued job unless `max_queued` jobs are already queued, or a dataset it names
    /// is gone (deleted since the submission checked it). Both are checked inside the insert's
    /// transaction, so concurrent submissions cannot overshoot the bound and a delete racing
    /// the submission fails this job alone, not the others in its commit. Returns once the job is committed (durable): submissions that arrive
    /// together share one commit, see [`group_commit`].
    pub async fn insert_job(&self, job: &NewJob<'_>, max_queued: i64) -> sqlx::Result<Insert> {
        let (reply, answer) = oneshot::channel();
        let submission = Submission {
            id: job.id.to_string(),
            kind: job.kind.to_string(),
            spec: job.spec.to_string(),
            datasets: job.datasets.to_vec(),
            max_queued,
            reply,
        };
        self.submissions
            .send(submission)
            .await
            .map_err(|_| sqlx::Error::PoolClosed)?;
        answer.await.map_err(|_| sqlx::Error::PoolClosed)?
    }

    pub async fn job(&self, id: &str) -> sqlx::Result<Option<JobRow>> {
        sqlx::query_as(&format!("SELECT {ROW_COLUMNS} FROM jobs WHERE id = ?1"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    /// The job's status and its result JSON (present once it succeeded).
    pub async fn job_result(&self, id: &str) -> sqlx::Result<Option<(String, Option<String>)>> {
        let status: Option<String> = sqlx::query_scalar("SELECT status FROM jobs WHERE id = ?1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        let Some(status) = status else {
            return Ok(None);
        };
        if status != "succeeded" {
            return Ok(Some((status, None)));
        }
        let row: Option<(String, bool)> = sqlx::query_as(
            "SELECT result, points_from_sweep_points FROM results WHERE job_id = ?1",
        )
        .bind(id)
        .fetch_optional(&self.bulk)
        .await?;
        let result = match row {
            Some((head, true)) => {
                let points = self.sweep_points(id).await?;
                // Megabytes for a big sweep: joined off the async threads.
                let joined = tokio::task::spawn_blocking(move || {
                    crate::jobs::sweep::with_points(&head, points.iter().map(|p| p.result.as_str()))
                })
                .await
                .map_err(|e| sqlx::Error::Protocol(format!("joining a sweep's points: {e}")))?;
                Some(joined)
            }
            Some((whole, false)) => Some(whole),
            None => None,
        };
        Ok(Some((status, result)))
    }

    /// The job's spec as submitted.
    pub async fn job_spec(&self, id: &str) -> sqlx::Result<Option<String>> {
        sqlx::query_scalar("SELECT spec FROM jobs WHERE id = ?1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    /// Up to `filter.limit` jobs in the filter's order, starting after its cursor.
    pub async fn list_jobs(&self, filter: &ListFilter) -> sqlx::Result<Vec<JobRow>> {
        let mut q: QueryBuilder<Sqlite> =
            QueryBuilder::new(format!("SELECT {ROW_COLUMNS} FROM jobs WHERE 1 = 1"));
        if let Some(status) = filter.status {
            q.push(" AND status = ").push_bind(status.as_str());
        }
        if let Some(kind) = &filter.kind {
            q.push(" AND kind = ").push_bind(kind.clone());
        }
        if let Some(t) = filter.created_after_ms {
            q.push(" AND created_at >= ").push_bind(t);
        }
        if let Some(t) = filter.created_before_ms {
            q.push(" AND created_at < ").push_bind(t);
        }
        // Column names come from the FIGURES constant, never from the request.
        for (column, lo, hi) in &filter.figure_ranges {
            if let Some(lo) = lo {
                q.push(format!(" AND {column} >= ")).push_bind(*lo);
            }
            if let Some(hi) = hi {
                q.push(format!(" AND {column} <= ")).push_bind(*hi);
            }
        }
        let (cmp, dir) = if filter.descending {
            ("<", "DESC")
        } else {
            (">", "ASC")
        };
        match filter.sort {
            SortKey::Created => {
                if let Some(Cursor::Created { seq }) = filter.after {
                    q.push(format!(" AND seq {cmp} ")).push_bind(seq);
                }
                q.push(format!(" ORDER BY seq {dir}"));
            }
            SortKey::Figure(column) => {
                q.push(format!(" AND {column} IS NOT NULL"));
                if let Some(Cursor::Figure { value, seq }) = filter.after {
                    q.push(format!(" AND ({column} {cmp} "))
                        .push_bind(value)
                        .push(format!(" OR ({column} = "))
                        .push_bind(value)
                        .push(format!(" AND seq {cmp} "))
                        .push_bind(seq)
                        .push("))");
                }
                q.push(format!(" ORDER BY {column} {dir}, seq {dir}"));
            }
        }
        q.push(" LIMIT ").push_bind(filter.limit);
        q.build_query_as().fetch_all(&self.pool).await
    }

    /// Cancels a queued job at once; marks a running one so its worker stops it. Returns the
    /// job afterwards, or `None` when there is no such job.
    pub async fn request_cancel(&self, id: &str) -> sqlx::Result<Option<JobRow>> {
        // SET expressions all see the row as it was before the update.
        sqlx::query_as(&format!(
            "UPDATE jobs SET \
               status = CASE WHEN status = 'queued' THEN 'cancelled' ELSE status END, \
               finished_at = CASE WHEN status = 'queued' THEN ?2 ELSE finished_at END, \
               cancel_requested = CASE WHEN status IN ('queued', 'running') THEN 1 \
                                  ELSE cancel_requested END \
             WHERE id = ?1 RETURNING {ROW_COLUMNS}"
        ))
        .bind(id)
        .bind(now_ms())
        .fetch_optional(&self.writer)
        .await
    }

    /// Claims the oldest queued job in one statement: status, lease and attempt counter change
    /// together, so two workers can never claim the same run.
    pub async fn claim(&self, lease_ms: i64) -> sqlx::Result<Option<Claimed>> {
        let now = now_ms();
        sqlx::query_as(
            "UPDATE jobs SET status = 'running', attempts = attempts + 1, lease_until = ?1, \
               started_at = ?2, progress = 0 \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1) \
               AND status = 'queued' \
             RETURNING id, spec, attempts",
        )
        .bind(now + lease_ms)
        .bind(now)
        .fetch_optional(&self.writer)
        .await
    }

    /// Writes progress (None: leaves it) and extends the lease. `Some(cancel_requested)` while
    /// this run still holds the job; `None` once it lost it (the worker should stop).
    pub async fn heartbeat(
        &self,
        id: &str,
        attempt: i64,
        progress: Option<f64>,
        lease_ms: i64,
    ) -> sqlx::Result<Option<bool>> {
        sqlx::query_scalar(
            "UPDATE jobs SET progress = COALESCE(?3, progress), lease_until = ?4 \
             WHERE id = ?1 AND attempts = ?2 AND status = 'running' \
             RETURNING cancel_requested",
        )
        .bind(id)
        .bind(attempt)
        .bind(progress)
        .bind(now_ms() + lease_ms)
        .fetch_optional(&self.writer)
        .await
    }

    /// Records how a run ended: a result in the bulk database, then the status in one
    /// statement (a result is never half written, and a job reads succeeded only once its
    /// result is committed). `false` when this run no longer holds the job.
    pub async fn finish(&self, id: &str, attempt: i64, outcome: &Outcome) -> sqlx::Result<bool> {
        let (status, result, figures, code, message, field) = match outcome {
            Outcome::Succeeded {
                result,
                figures,
                sweep_points,
            } => (
                "succeeded",
                Some((result.as_str(), *sweep_points)),
                *figures,
                None,
                None,
                None,
            ),
            Outcome::Failed {
                code,
                message,
                field,
            } => (
                "failed",
                None,
                KeyFigures::default(),
                Some(code.as_str()),
                Some(message.as_str()),
                field.as_deref(),
            ),
            Outcome::Cancelled => (
                "cancelled",
                None,
                KeyFigures::default(),
                Some("cancelled"),
                Some("cancelled on request"),
                None,
            ),
        };
        if let Some((result, sweep_points)) = result {
            // The result first, in the bulk file (its lock, not the jobs file's): once the
            // job reads succeeded below, its result is there. Fenced by a check, not by the
            // write itself; a run that lost the job writes the same deterministic bytes.
            if !self.holds(id, attempt).await? {
                return Ok(false);
            }
            let mut tx = self.bulk.begin().await?;
            if let Some(expected) = sweep_points {
                let stored = super::sweeps::points_stored_in(&mut tx, id).await?;
                if stored != expected as i64 {
                    // Not marked succeeded with points missing: the lease expires and the
                    // next run computes them.
                    return Err(sqlx::Error::Protocol(format!(
                        "the sweep has {stored} of its {expected} points stored"
                    )));
                }
            }
            sqlx::query(
                "INSERT INTO results (job_id, result, points_from_sweep_points) \
                 VALUES (?1, ?2, ?3) ON CONFLICT (job_id) DO UPDATE SET \
                 result = excluded.result, \
                 points_from_sweep_points = excluded.points_from_sweep_points",
            )
            .bind(id)
            .bind(result)
            .bind(sweep_points.is_some())
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
        }
        let done = sqlx::query(
            "UPDATE jobs SET status = ?3, kl_nats = ?4, du_variance_px2 = ?5, \
               dv_variance_px2 = ?6, p_exceed_1px = ?7, error_code = ?8, error_message = ?9, \
               error_field = ?10, finished_at = ?11, lease_until = NULL, \
               progress = CASE WHEN ?3 = 'succeeded' THEN 1 ELSE progress END \
             WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
        )
        .bind(id)
        .bind(attempt)
        .bind(status)
        .bind(figures.kl_nats)
        .bind(figures.du_variance_px2)
        .bind(figures.dv_variance_px2)
        .bind(figures.p_exceed_1px)
        .bind(code)
        .bind(message)
        .bind(field)
        .bind(now_ms())
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Puts a run the server is shutting down on back in the queue without counting it as an
    /// attempt (an orderly stop is not the job's fault).
    pub async fn release(&self, id: &str, attempt: i64) -> sqlx::Result<bool> {
        let done = sqlx::query(
            "UPDATE jobs SET status = 'queued', attempts = attempts - 1, lease_until = NULL, \
               started_at = NULL, progress = 0 \
             WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
        )
        .bind(id)
        .bind(attempt)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Re-queues running jobs whose lease expired (their worker died or stalled); those that
    /// already had `max_attempts` runs fail with the reason. Returns (re-queued, failed).
    pub async fn requeue_expired(&self, max_attempts: i64) -> sqlx::Result<(u64, u64)> {
        let now = now_ms();
        // A run whose cancel was asked for ends cancelled, not run again.
        sqlx::query(
            "UPDATE jobs SET status = 'cancelled', lease_until = NULL, finished_at = ?1, \
               error_code = 'cancelled', error_message = 'cancelled on request' \
             WHERE status = 'running' AND lease_until < ?1 AND cancel_requested = 1",
        )
        .bind(now)
        .execute(&self.writer)
        .await?;
        let failed = sqlx::query(
            "UPDATE jobs SET status = 'failed', lease_until = NULL, finished_at = ?1, \
               error_code = 'attempts_exhausted', \
               error_message = 'the job was interrupted ' || attempts || \
                 ' times (the server stopped or its worker stalled while it ran); giving up' \
             WHERE status = 'running' AND lease_until < ?1 AND attempts >= ?2",
        )
        .bind(now)
        .bind(max_attempts)
        .execute(&self.writer)
        .await?
        .rows_affected();
        let requeued = sqlx::query(
            "UPDATE jobs SET status = 'queued', lease_until = NULL, progress = 0 \
             WHERE status = 'running' AND lease_until < ?1",
        )
        .bind(now)
        .execute(&self.writer)
        .await?
        .rows_affected();
        Ok((requeued, failed))
    }

    pub async fn queued_count(&self) -> sqlx::Result<i64> {
        sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'queued'")
            .fetch_one(&self.pool)
            .await
    }

    pub async fn job_metrics(&self) -> sqlx::Result<JobMetrics> {
        let by_status: Vec<(String, i64)> =
            sqlx::query_as("SELECT status, COUNT(*) FROM jobs GROUP BY status")
                .fetch_all(&self.pool)
                .await?;
        let mut sql = String::from("SELECT COUNT(*), COALESCE(SUM(d), 0.0)");
        for b in DURATION_BUCKETS_S {
            sql.push_str(&format!(", COALESCE(SUM(d <= {b}), 0)"));
        }
        sql.push_str(
            " FROM (SELECT (finished_at - started_at) / 1000.0 AS d FROM jobs \
               WHERE status = 'succeeded' AND started_at IS NOT NULL)",
        );
        let row = sqlx::query(&sql).fetch_one(&self.pool).await?;
        use sqlx::Row;
        let duration_count: i64 = row.try_get(0)?;
        let duration_sum_s: f64 = row.try_get(1)?;
        let mut duration_buckets = Vec::new();
        for (i, b) in DURATION_BUCKETS_S.iter().enumerate() {
            duration_buckets.push((*b, row.try_get::<i64, _>(i + 2)?));
        }
        Ok(JobMetrics {
            by_status,
            duration_buckets,
            duration_count,
            duration_sum_s,
        })
    }
}

/// What became of a submission.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Insert {
    Queued,
    QueueFull,
    /// A dataset the job names (this id) no longer exists.
    DatasetGone(String),
}

/// A submission waiting for the group commit.
#[derive(Debug)]
pub(super) struct Submission {
    id: String,
    kind: String,
    spec: String,
    datasets: Vec<String>,
    max_queued: i64,
    reply: oneshot::Sender<sqlx::Result<Insert>>,
}

/// Most submissions one commit carries.
const GROUP_COMMIT_MAX: usize = 256;

/// How often the WAL is copied back into the database file.
const CHECKPOINT_INTERVAL: std::time::Duration = std::time::Duration::from_secs(1);

/// Group commit: every submission waiting when the writer is free goes into one transaction,
/// so many concurrent clients share one fsync (`synchronous=FULL` keeps every 202 durable)
/// instead of queueing behind one fsync each. Each waiter is answered after the commit.
///
/// Checkpoints in two steps. Every [`CHECKPOINT_INTERVAL`] a PASSIVE checkpoint from a
/// reading connection copies the WAL back into the database file beside the writer, not in
/// its way (inside the writer's commits it stalled their submissions for the whole copy).
/// Under a steady stream of commits that copy never catches up with the WAL's end, and
/// SQLite starts the WAL over only once every frame is copied: it grew without bound
/// (200 MB in 15 s of load), each commit appending to a growing file. So when the reader's
/// copy is done, the writer copies the few frames committed meanwhile, between two groups;
/// the next commit then starts the WAL over. Ends when every [`Store`] (every sender) is gone.
pub(super) async fn group_commit(
    writer: sqlx::SqlitePool,
    reader: sqlx::SqlitePool,
    mut inbox: mpsc::Receiver<Submission>,
) {
    let mut checkpoint = tokio::time::interval(CHECKPOINT_INTERVAL);
    let (copied, mut reader_copied) = mpsc::channel::<()>(1);
    loop {
        let first = tokio::select! {
            s = inbox.recv() => match s {
                Some(s) => s,
                None => return,
            },
            _ = checkpoint.tick() => {
                let reader = reader.clone();
                let copied = copied.clone();
                // Beside the writer, not in its way: the next group need not wait for it.
                tokio::spawn(async move {
                    match sqlx::query("PRAGMA wal_checkpoint(PASSIVE)").execute(&reader).await {
                        Ok(_) => {
                            let _ = copied.try_send(());
                        }
                        Err(e) => {
                            tracing::warn!(error = %e, "WAL checkpoint failed; the next one retries")
                        }
                    }
                });
                continue;
            }
            Some(()) = reader_copied.recv() => {
                // Only what was committed during the reader's copy is left: a short stop.
                if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)").execute(&writer).await {
                    tracing::warn!(error = %e, "WAL checkpoint failed; the next one retries");
                }
                continue;
            }
        };
        let mut batch = vec![first];
        while batch.len() < GROUP_COMMIT_MAX {
            match inbox.try_recv() {
                Ok(s) => batch.push(s),
                Err(_) => break,
            }
        }
        match insert_batch(&writer, &batch).await {
            Ok(inserted) => {
                for (s, ok) in batch.into_iter().zip(inserted) {
                    let _ = s.reply.send(Ok(ok));
                }
            }
            Err(e) => {
                // The error is not Clone: each waiter gets its kind (busy, to retry) and text.
                let busy = super::is_busy(&e);
                let message = e.to_string();
                for s in batch {
                    let error = if busy {
                        sqlx::Error::PoolTimedOut
                    } else {
                        sqlx::Error::Protocol(message.clone())
                    };
                    let _ = s.reply.send(Err(error));
                }
                tracing::warn!(error = %message, "a group commit failed; its submitters are told");
            }
        }
    }
}

async fn insert_batch(
    writer: &sqlx::SqlitePool,
    batch: &[Submission],
) -> sqlx::Result<Vec<Insert>> {
    let mut tx = writer.begin().await?;
    // Counted once per batch, not per insert (a count walks every queued job): inside this
    // transaction on the one writing connection nothing else changes it.
    let mut queued: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM jobs WHERE status = 'queued'")
        .fetch_one(&mut *tx)
        .await?;
    let mut inserted = Vec::with_capacity(batch.len());
    for s in batch {
        if queued >= s.max_queued {
            inserted.push(Insert::QueueFull);
            continue;
        }
        let mut gone = None;
        for dataset in &s.datasets {
            let present: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM datasets WHERE id = ?1")
                .bind(dataset)
                .fetch_one(&mut *tx)
                .await?;
            if present == 0 {
                gone = Some(dataset.clone());
                break;
            }
        }
        if let Some(id) = gone {
            inserted.push(Insert::DatasetGone(id));
            continue;
        }
        sqlx::query("INSERT INTO jobs (id, kind, spec, created_at) VALUES (?1, ?2, ?3, ?4)")
            .bind(&s.id)
            .bind(&s.kind)
            .bind(&s.spec)
            .bind(now_ms())
            .execute(&mut *tx)
            .await?;
        queued += 1;
        for dataset in &s.datasets {
            sqlx::query("INSERT OR IGNORE INTO job_datasets (job_id, dataset_id) VALUES (?1, ?2)")
                .bind(&s.id)
                .bind(dataset)
                .execute(&mut *tx)
                .await?;
        }
        inserted.push(Insert::Queued);
    }
    tx.commit().await?;
    Ok(inserted)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::datasets::{DatasetRow, DeleteOutcome};

    /// A delete that lands between a submission's dataset check and its insert fails that
    /// submission alone; the jobs committed beside it are queued.
    #[tokio::test]
    async fn a_job_whose_dataset_is_gone_fails_alone_in_its_commit() {
        let dir = tempfile::tempdir().expect("temp dir");
        let store = Store::open(&dir.path().join("occsim.db"))
            .await
            .expect("store");
        let dataset = DatasetRow {
            id: "d1".into(),
            format: "csv".into(),
            filename: "flows.csv".into(),
            bytes: 1,
            path: "d1.csv".into(),
            details: "{}".into(),
            created_at: 0,
        };
        store.insert_dataset(&dataset).await.expect("dataset");
        assert!(matches!(
            store.delete_dataset("d1").await.expect("delete"),
            DeleteOutcome::Deleted { .. }
        ));
        let (none, named) = (Vec::new(), vec!["d1".to_string()]);
        let job = |id, datasets| NewJob {
            id,
            kind: "simulate",
            spec: "{}",
            datasets,
        };
        let (j1, j2, j3) = (job("j1", &none), job("j2", &named), job("j3", &none));
        let (a, b, c) = tokio::join!(
            store.insert_job(&j1, 100),
            store.insert_job(&j2, 100),
            store.insert_job(&j3, 100),
        );
        assert_eq!(a.expect("j1"), Insert::Queued);
        assert_eq!(b.expect("j2"), Insert::DatasetGone("d1".into()));
        assert_eq!(c.expect("j3"), Insert::Queued);
        assert!(store.job("j1").await.expect("read").is_some());
        assert!(store.job("j2").await.expect("read").is_none());
        assert!(store.job("j3").await.expect("read").is_some());
    }
}
