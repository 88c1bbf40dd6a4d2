//! A sweep's finished points, stored as they finish in the bulk database
//! (`migrations/bulk/`), and its per-point progress in the jobs database
//! (`migrations/0002_sweep_progress.sql`).

use sqlx::{QueryBuilder, Row, Sqlite};

use super::Store;

/// Rows of one multi-row insert (fewer statements per batch): 4 parameters each, well under
/// SQLite's 32,766.
const POINTS_PER_STATEMENT: usize = 1000;

/// A stored point: its index, the run that computed it, and its JSON.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct StoredPoint {
    pub point_index: i64,
    pub attempt: i64,
    pub result: String,
}

impl Store {
    /// Notes a sweep's size when a run starts, with the points already stored.
    pub async fn start_sweep(&self, id: &str, points_total: usize) -> sqlx::Result<()> {
        let done = self.points_stored(id).await?;
        sqlx::query(
            "INSERT INTO sweep_progress (job_id, points_total, points_done) VALUES (?1, ?2, ?3) \
             ON CONFLICT (job_id) DO UPDATE SET points_total = excluded.points_total, \
               points_done = excluded.points_done",
        )
        .bind(id)
        .bind(points_total as i64)
        .bind(done)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    async fn points_stored(&self, id: &str) -> sqlx::Result<i64> {
        let mut conn = self.bulk.acquire().await?;
        points_stored_in(&mut conn, id).await
    }

    /// Whether run `attempt` still holds the job.
    pub(super) async fn holds(&self, id: &str, attempt: i64) -> sqlx::Result<bool> {
        let row: Option<i64> = sqlx::query_scalar(
            "SELECT 1 FROM jobs WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
        )
        .bind(id)
        .bind(attempt)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.is_some())
    }

    /// Stores finished points `(index, json)` of run `attempt`, then their count as the
    /// sweep's progress; `false`, and nothing written, once that run no longer holds the job.
    /// A point already stored is kept (points are deterministic; the first copy is as good,
    /// which is also why a run that loses the job between the check and the write does no
    /// harm).
    pub async fn record_points(
        &self,
        id: &str,
        attempt: i64,
        points: &[(usize, String)],
    ) -> sqlx::Result<bool> {
        if !self.holds(id, attempt).await? {
            return Ok(false);
        }
        let mut tx = self.bulk.begin().await?;
        for chunk in points.chunks(POINTS_PER_STATEMENT) {
            let mut q: QueryBuilder<Sqlite> = QueryBuilder::new(
                "INSERT INTO sweep_points (job_id, point_index, attempt, result) ",
            );
            q.push_values(chunk, |mut row, (index, result)| {
                row.push_bind(id)
                    .push_bind(*index as i64)
                    .push_bind(attempt)
                    .push_bind(result.as_str());
            });
            q.push(" ON CONFLICT DO NOTHING");
            q.build().execute(&mut *tx).await?;
        }
        let done = points_stored_in(&mut tx, id).await?;
        tx.commit().await?;
        let held = sqlx::query(
            "UPDATE sweep_progress SET points_done = ?3 WHERE job_id = ?1 AND EXISTS \
               (SELECT 1 FROM jobs WHERE id = ?1 AND attempts = ?2 AND status = 'running')",
        )
        .bind(id)
        .bind(attempt)
        .bind(done)
        .execute(&self.writer)
        .await?;
        Ok(held.rows_affected() == 1)
    }

    /// The sweep's stored points in index order.
    pub async fn sweep_points(&self, id: &str) -> sqlx::Result<Vec<StoredPoint>> {
        sqlx::query_as(
            "SELECT point_index, attempt, result FROM sweep_points WHERE job_id = ?1 \
             ORDER BY point_index",
        )
        .bind(id)
        .fetch_all(&self.bulk)
        .await
    }

    /// How many points a sweep has stored, of how many (`None` before its first run).
    pub async fn sweep_progress(&self, id: &str) -> sqlx::Result<Option<(i64, i64)>> {
        let row =
            sqlx::query("SELECT points_done, points_total FROM sweep_progress WHERE job_id = ?1")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?;
        Ok(row.map(|r| (r.get(0), r.get(1))))
    }
}

/// How many points of sweep `id` the bulk database holds, read on `conn` (inside a
/// transaction, the count its writes see).
pub(super) async fn points_stored_in(
    conn: &mut sqlx::SqliteConnection,
    id: &str,
) -> sqlx::Result<i64> {
    sqlx::query_scalar("SELECT COUNT(*) FROM sweep_points WHERE job_id = ?1")
        .bind(id)
        .fetch_one(conn)
        .await
}
