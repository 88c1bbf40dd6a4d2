//! The service's SQLite store: jobs, their results and uploaded datasets. Runtime-checked
//! `sqlx::query`/`query_as` (no offline query cache); every statement is exercised by the
//! HTTP tests.

pub mod datasets;
pub mod jobs;
pub mod sweeps;

use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::SqlitePool;

/// A handle on the database; cheap to clone (the pools are reference counted).
#[derive(Clone, Debug)]
pub struct Store {
    /// Readers: WAL lets them run beside the writer.
    pub pool: SqlitePool,
    /// The one writing connection. SQLite has one writer at a time; queueing writes here
    /// (FIFO in the pool) is far faster under load than letting connections race for the
    /// lock and back off in SQLite's busy handler.
    writer: SqlitePool,
    /// The bulk database (results, sweeps' finished points): its own file, so its big writes
    /// never hold the lock that submissions and heartbeats need (`migrations/bulk/`).
    bulk: SqlitePool,
    /// Job submissions for the group-commit task (`jobs::group_commit`), which owns the
    /// batching; a bounded channel, so a stalled disk pushes back on submitters.
    submissions: tokio::sync::mpsc::Sender<jobs::Submission>,
}

impl Store {
    /// Opens (creating if missing) and migrates the database at `path`.
    pub async fn open(path: &Path) -> anyhow::Result<Self> {
        use anyhow::Context;
        // Set on the connect options, not once through the pool: every connection the pool
        // opens later gets them too.
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            // FULL: a 202 means the job is on disk, even across a power cut.
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        // The writer never checkpoints inside a commit (that would stall the submissions
        // in it for the whole copy); `checkpoints` does it beside it instead.
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options.clone().pragma("wal_autocheckpoint", "0"))
            .await
            .with_context(|| format!("cannot open the database {}", path.display()))?;
        sqlx::migrate!("./migrations")
            .run(&writer)
            .await
            .context("cannot migrate the database")?;
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(options.clone())
            .await
            .with_context(|| format!("cannot open the database {}", path.display()))?;
        let bulk_path = bulk_path(path);
        let bulk = SqlitePoolOptions::new()
            .max_connections(2)
            .acquire_timeout(Duration::from_secs(30))
            // The jobs file's settings, FULL included: a job marked succeeded must find its
            // result after a power cut.
            .connect_with(options.clone().filename(&bulk_path))
            .await
            .with_context(|| format!("cannot open the database {}", bulk_path.display()))?;
        sqlx::migrate!("./migrations/bulk")
            .run(&bulk)
            .await
            .context("cannot migrate the bulk database")?;
        let (submissions, inbox) = tokio::sync::mpsc::channel(4096);
        tokio::spawn(jobs::group_commit(writer.clone(), pool.clone(), inbox));
        Ok(Self {
            pool,
            writer,
            bulk,
            submissions,
        })
    }
}

impl Store {
    /// The writing connection's pool, for tests that hold it.
    #[cfg(test)]
    pub(crate) fn writer_for_tests(&self) -> &SqlitePool {
        &self.writer
    }

    /// This database's identity (migrations/0003_instance.sql), which its data directory
    /// records.
    pub async fn instance_id(&self) -> sqlx::Result<String> {
        sqlx::query_scalar("SELECT id FROM instance LIMIT 1")
            .fetch_one(&self.pool)
            .await
    }
}

/// Whether `e` says the database was too busy to answer in time (no connection free within
/// the pool's timeout, or another connection's lock still held after `busy_timeout`): the
/// statement did nothing and may be retried. Not SQLITE_LOCKED: without a shared cache that is
/// a conflict within one connection, a bug that a retry would meet again.
pub fn is_busy(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::PoolTimedOut => true,
        // SQLITE_BUSY (5) and its extended codes (low byte 5: recovery, snapshot, timeout).
        sqlx::Error::Database(db) => db
            .code()
            .and_then(|c| c.parse::<i64>().ok())
            .is_some_and(|c| c & 0xff == 5),
        _ => false,
    }
}

/// The bulk database beside the jobs database `db`: `occsim.db` -> `occsim.bulk.db`.
pub fn bulk_path(db: &Path) -> std::path::PathBuf {
    let stem = db.file_stem().unwrap_or_default().to_string_lossy();
    db.with_file_name(format!("{stem}.bulk.db"))
}

/// Now, in Unix milliseconds (the store's time unit).
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// Unix milliseconds as RFC 3339 UTC with milliseconds (`2026-12-13T12:40:00.000Z`).
pub fn rfc3339(ms: i64) -> String {
    let t = UNIX_EPOCH + Duration::from_millis(ms.max(0) as u64);
    humantime::format_rfc3339_millis(t).to_string()
}

/// Parses RFC 3339 (`2026-12-13T12:40:00Z`, fractions and offsets `Z` only) to Unix ms.
pub fn parse_rfc3339(text: &str) -> Option<i64> {
    // A numeric offset (`+05:30`, `-05:00`) after the time: the local time less the offset.
    let (local, offset_ms) = match text.len().checked_sub(6).map(|i| text.split_at(i)) {
        Some((local, off)) if local.contains(['T', 't', ' ']) && is_offset(off) => {
            let sign = if off.starts_with('-') { -1 } else { 1 };
            let (h, m): (i64, i64) = (off[1..3].parse().ok()?, off[4..6].parse().ok()?);
            (local, sign * (h * 60 + m) * 60_000)
        }
        _ => (text.trim_end_matches(['Z', 'z']), 0),
    };
    let t = humantime::parse_rfc3339_weak(local).ok()?;
    t.duration_since(UNIX_EPOCH)
        .ok()
        .map(|d| d.as_millis() as i64 - offset_ms)
}

/// `+HH:MM` or `-HH:MM` with hours below 24 and minutes below 60.
fn is_offset(s: &str) -> bool {
    let b = s.as_bytes();
    b.len() == 6
        && matches!(b[0], b'+' | b'-')
        && b[3] == b':'
        && [1, 2, 4, 5].iter().all(|&i| b[i].is_ascii_digit())
        && s[1..3] < *"24"
        && s[4..6] < *"60"
}

/// A fresh opaque id, 32 hex digits: the time in ms (48 bits), then 80 random bits. Ids in
/// time order are inserted at the end of the id index; random ones landed on a random page
/// of it each, so every group commit of n jobs wrote about n pages (tens of MB/s at full
/// submission rate, and the fsyncs that submissions wait for grew with it).
pub fn new_id() -> String {
    let ms = (now_ms() as u128) & ((1 << 48) - 1);
    let random = rand::random::<u128>() >> 48;
    format!("{:032x}", (ms << 80) | random)
}

/// The creation time (Unix ms) a [`new_id`] carries; None for a name that is not one.
pub fn id_time_ms(id: &str) -> Option<i64> {
    if id.len() != 32 || !id.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')) {
        return None;
    }
    i64::from_str_radix(&id[..12], 16).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_unique_hex_and_in_time_order() {
        let first = new_id();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let ids: Vec<String> = (0..1000).map(|_| new_id()).collect();
        let unique: std::collections::HashSet<&String> = ids.iter().collect();
        assert_eq!(unique.len(), ids.len());
        for id in &ids {
            assert_eq!(id.len(), 32);
            assert!(id.bytes().all(|b| b.is_ascii_hexdigit()));
            assert!(*id > first, "{id} is not after {first}");
        }
    }

    /// SQLite's own "database is locked" (another connection holds the write lock past the
    /// busy timeout) reads as busy, like a pool timeout; other errors do not.
    #[tokio::test]
    async fn a_locked_database_reads_as_busy() {
        use sqlx::{ConnectOptions, Connection};
        let dir = tempfile::tempdir().unwrap();
        let options = SqliteConnectOptions::new()
            .filename(dir.path().join("b.db"))
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .busy_timeout(Duration::ZERO);
        let mut holder = options.connect().await.unwrap();
        sqlx::query("CREATE TABLE t (x)")
            .execute(&mut holder)
            .await
            .unwrap();
        let mut other = options.connect().await.unwrap();
        let mut tx = holder.begin().await.unwrap();
        sqlx::query("INSERT INTO t VALUES (1)")
            .execute(&mut *tx)
            .await
            .unwrap();
        let e = sqlx::query("INSERT INTO t VALUES (2)")
            .execute(&mut other)
            .await
            .unwrap_err();
        assert!(is_busy(&e), "{e:?}");
        assert!(is_busy(&sqlx::Error::PoolTimedOut));
        let e = sqlx::query("SELECT * FROM missing")
            .execute(&mut other)
            .await
            .unwrap_err();
        assert!(!is_busy(&e), "{e:?}");
        tx.rollback().await.unwrap();
    }

    #[test]
    fn times_round_trip_through_rfc3339() {
        let ms = 1_797_158_400_123;
        let text = rfc3339(ms);
        assert!(text.ends_with('Z'), "{text}");
        assert_eq!(parse_rfc3339(&text), Some(ms));
        assert_eq!(parse_rfc3339("yesterday"), None);
        // Numeric offsets name the same instant.
        let utc = parse_rfc3339("2026-12-20T05:00:00Z").unwrap();
        assert_eq!(parse_rfc3339("2026-12-20T00:00:00-05:00"), Some(utc));
        assert_eq!(parse_rfc3339("2026-12-20T10:30:00+05:30"), Some(utc));
        assert_eq!(parse_rfc3339("2026-12-20T05:00:00+00:00"), Some(utc));
        assert_eq!(parse_rfc3339("2026-12-20T05:00:00+25:00"), None);
    }
}
