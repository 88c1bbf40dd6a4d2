//! Uploaded datasets: metadata rows; the files live under the server's data directory.

use super::{now_ms, Store};

#[derive(Debug, Clone, sqlx::FromRow)]
pub struct DatasetRow {
    pub id: String,
    pub format: String,
    pub filename: String,
    pub bytes: i64,
    pub path: String,
    pub details: String,
    pub created_at: i64,
}

pub enum DeleteOutcome {
    Deleted {
        path: String,
    },
    NotFound,
    /// Unfinished jobs read it; the count says how many.
    InUse(i64),
}

impl Store {
    pub async fn insert_dataset(&self, d: &DatasetRow) -> sqlx::Result<()> {
        sqlx::query(
            "INSERT INTO datasets (id, format, filename, bytes, path, details, created_at) \
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
        )
        .bind(&d.id)
        .bind(&d.format)
        .bind(&d.filename)
        .bind(d.bytes)
        .bind(&d.path)
        .bind(&d.details)
        .bind(d.created_at)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    pub async fn dataset(&self, id: &str) -> sqlx::Result<Option<DatasetRow>> {
        sqlx::query_as(
            "SELECT id, format, filename, bytes, path, details, created_at \
             FROM datasets WHERE id = ?1",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await
    }

    /// A page of datasets, newest stored first (by `created_at`, then id), after the cursor's
    /// (created_at, id) when given; `format` filters. Asks for `limit` rows.
    pub async fn list_datasets(
        &self,
        format: Option<&str>,
        after: Option<(i64, &str)>,
        limit: i64,
    ) -> sqlx::Result<Vec<DatasetRow>> {
        let (at, id) = after.unzip();
        sqlx::query_as(
            "SELECT id, format, filename, bytes, path, details, created_at FROM datasets \
             WHERE (?1 IS NULL OR format = ?1) \
               AND (?2 IS NULL OR created_at < ?2 OR (created_at = ?2 AND id < ?3)) \
             ORDER BY created_at DESC, id DESC LIMIT ?4",
        )
        .bind(format)
        .bind(at)
        .bind(id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await
    }

    /// Deletes a dataset no queued or running job reads, in one statement so a job submitted
    /// meanwhile cannot slip in between the check and the delete.
    pub async fn delete_dataset(&self, id: &str) -> sqlx::Result<DeleteOutcome> {
        let deleted: Option<String> = sqlx::query_scalar(
            "DELETE FROM datasets WHERE id = ?1 AND NOT EXISTS ( \
               SELECT 1 FROM job_datasets jd JOIN jobs j ON j.id = jd.job_id \
               WHERE jd.dataset_id = ?1 AND j.status IN ('queued', 'running')) \
             RETURNING path",
        )
        .bind(id)
        .fetch_optional(&self.writer)
        .await?;
        if let Some(path) = deleted {
            return Ok(DeleteOutcome::Deleted { path });
        }
        let users: Option<i64> = sqlx::query_scalar(
            "SELECT (SELECT COUNT(*) FROM job_datasets jd JOIN jobs j ON j.id = jd.job_id \
               WHERE jd.dataset_id = d.id AND j.status IN ('queued', 'running')) \
             FROM datasets d WHERE d.id = ?1",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(match users {
            Some(n) => DeleteOutcome::InUse(n),
            None => DeleteOutcome::NotFound,
        })
    }

    /// Every dataset's id.
    pub async fn dataset_ids(&self) -> sqlx::Result<std::collections::HashSet<String>> {
        let ids: Vec<String> = sqlx::query_scalar("SELECT id FROM datasets")
            .fetch_all(&self.pool)
            .await?;
        Ok(ids.into_iter().collect())
    }

    /// The server-owned files of the given datasets (those that exist).
    pub async fn dataset_paths(&self, ids: &[String]) -> sqlx::Result<Vec<(String, String)>> {
        let mut out = Vec::with_capacity(ids.len());
        for id in ids {
            let path: Option<String> =
                sqlx::query_scalar("SELECT path FROM datasets WHERE id = ?1")
                    .bind(id)
                    .fetch_optional(&self.pool)
                    .await?;
            if let Some(p) = path {
                out.push((id.clone(), p));
            }
        }
        Ok(out)
    }
}

pub fn new_row(
    id: String,
    format: &str,
    filename: String,
    bytes: i64,
    path: String,
    details: serde_json::Value,
) -> DatasetRow {
    DatasetRow {
        id,
        format: format.to_string(),
        filename,
        bytes,
        path,
        details: details.to_string(),
        created_at: now_ms(),
    }
}
