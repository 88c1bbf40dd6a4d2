//! A sweep's finished points, stored as they finish (see `migrations/0002_sweep_points.sql`).

use sqlx::Row;

use super::Store;

/// A stored point: its index, the run that computed it, and its JSON.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct StoredPoint {
    pub point_index: i64,
    pub attempt: i64,
    pub result: String,
}

impl Store {
    /// Notes a sweep's size when a run starts; counts the points already stored.
    pub async fn start_sweep(&self, id: &str, points_total: usize) -> sqlx::Result<()> {
        sqlx::query(
            "INSERT INTO sweep_progress (job_id, points_total, points_done) \
             VALUES (?1, ?2, (SELECT COUNT(*) FROM sweep_points WHERE job_id = ?1)) \
             ON CONFLICT (job_id) DO UPDATE SET points_total = excluded.points_total, \
               points_done = excluded.points_done",
        )
        .bind(id)
        .bind(points_total as i64)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    /// Stores finished points `(index, json)` of run `attempt`, in one transaction fenced by
    /// (id, attempt): `false`, and nothing written, once that run no longer holds the job.
    /// A point already stored is kept (points are deterministic; the first copy is as good).
    pub async fn record_points(
        &self,
        id: &str,
        attempt: i64,
        points: &[(usize, String)],
    ) -> sqlx::Result<bool> {
        let mut tx = self.writer.begin().await?;
        let holds: Option<i64> = sqlx::query_scalar(
            "SELECT 1 FROM jobs WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
        )
        .bind(id)
        .bind(attempt)
        .fetch_optional(&mut *tx)
        .await?;
        if holds.is_none() {
            return Ok(false);
        }
        for (index, result) in points {
            sqlx::query(
                "INSERT INTO sweep_points (job_id, point_index, attempt, result) \
                 VALUES (?1, ?2, ?3, ?4) ON CONFLICT DO NOTHING",
            )
            .bind(id)
            .bind(*index as i64)
            .bind(attempt)
            .bind(result)
            .execute(&mut *tx)
            .await?;
        }
        sqlx::query(
            "UPDATE sweep_progress SET \
               points_done = (SELECT COUNT(*) FROM sweep_points WHERE job_id = ?1) \
             WHERE job_id = ?1",
        )
        .bind(id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(true)
    }

    /// The sweep's stored points in index order.
    pub async fn sweep_points(&self, id: &str) -> sqlx::Result<Vec<StoredPoint>> {
        sqlx::query_as(
            "SELECT point_index, attempt, result FROM sweep_points WHERE job_id = ?1 \
             ORDER BY point_index",
        )
        .bind(id)
        .fetch_all(&self.pool)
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
