//! `/v1/datasets`: upload measured data (multipart), read its metadata, delete it. The server
//! writes the files itself under its data directory; specs then name `{"dataset": "<id>"}`.

use std::path::{Path, PathBuf};

use axum::extract::multipart::MultipartRejection;
use axum::extract::{DefaultBodyLimit, Multipart, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Serialize;
use serde_json::{json, Value};
use tokio::io::AsyncWriteExt;
use utoipa_axum::{router::OpenApiRouter, routes};

use super::error::{Error, ErrorBody, Result};
use super::extract::{QueryParams, ResourceId};
use super::AppState;
use crate::store::datasets::{new_row, DatasetRow, DeleteOutcome};
use crate::store::{id_time_ms, new_id, now_ms, rfc3339, Store};

pub fn router(max_upload_bytes: usize) -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(upload_dataset, list_datasets))
        .routes(routes!(get_dataset, delete_dataset))
        .layer(DefaultBodyLimit::max(max_upload_bytes))
}

#[derive(Serialize, utoipa::ToSchema)]
pub struct Dataset {
    pub id: String,
    /// csv | npy | photron
    pub format: String,
    /// The uploaded file's name (the .cih/.cihx one for a Photron pair).
    pub filename: String,
    pub bytes: i64,
    /// What the upload check read: CSV columns and rows, .npy dtype and shape, ...
    #[schema(value_type = Object)]
    pub details: Value,
    pub created_at: String,
}

impl From<DatasetRow> for Dataset {
    fn from(r: DatasetRow) -> Self {
        Dataset {
            details: serde_json::from_str(&r.details).unwrap_or(Value::Null),
            id: r.id,
            format: r.format,
            filename: r.filename,
            bytes: r.bytes,
            created_at: rfc3339(r.created_at),
        }
    }
}

#[derive(Serialize, utoipa::ToSchema)]
pub struct DatasetPage {
    pub items: Vec<Dataset>,
    /// Pass as `cursor` for the next page; null on the last page.
    pub next_cursor: Option<String>,
}

/// The formats an upload is stored as.
const FORMATS: [&str; 3] = ["csv", "npy", "photron"];

/// List uploaded datasets, newest stored first; filter by format; page with `cursor`.
#[utoipa::path(get, path = "/v1/datasets", tag = "datasets",
    params(
        ("format" = Option<String>, Query, description = "csv | npy | photron"),
        ("limit" = Option<i64>, Query, description = "1..=1000, default 100"),
        ("cursor" = Option<String>, Query, description = "`next_cursor` of the previous page"),
    ),
    responses((status = 200, body = DatasetPage), (status = 400, body = ErrorBody)))]
pub async fn list_datasets(
    State(state): State<AppState>,
    QueryParams(params): QueryParams,
) -> Result<Json<DatasetPage>> {
    let bad = |field: &str, message: String| Error::bad_request("invalid_query", field, message);
    let (mut format, mut limit, mut cursor) = (None, 100_i64, None);
    // Sorted, so the error for several bad parameters is always about the same one.
    let mut names: Vec<&String> = params.keys().collect();
    names.sort();
    for name in names {
        let value = params[name].as_str();
        match name.as_str() {
            "format" => {
                if !FORMATS.contains(&value) {
                    return Err(bad(
                        "format",
                        format!(
                            "must be one of {}; got '{}'",
                            FORMATS.join(", "),
                            super::extract::truncate(value, 60)
                        ),
                    ));
                }
                format = Some(value);
            }
            "limit" => limit = super::extract::page_limit(value)?,
            "cursor" => {
                // `<created_at ms>_<id>`, as `next_cursor` gives it.
                let parsed = value
                    .split_once('_')
                    .and_then(|(at, id)| Some((at.parse::<i64>().ok()?, id)))
                    .filter(|(_, id)| id_time_ms(id).is_some());
                cursor =
                    Some(parsed.ok_or_else(|| {
                        bad("cursor", "is not a cursor this list returned".into())
                    })?);
            }
            other => {
                return Err(bad(
                    other,
                    format!(
                        "unknown query parameter '{}'; this list takes format, limit and cursor",
                        super::extract::truncate(other, 60)
                    ),
                ))
            }
        }
    }
    // One row more than the page, to see whether another page follows.
    let mut rows = state
        .queue
        .store
        .list_datasets(format, cursor, limit + 1)
        .await?;
    let next_cursor = if rows.len() as i64 > limit {
        rows.truncate(limit as usize);
        rows.last().map(|r| format!("{}_{}", r.created_at, r.id))
    } else {
        None
    };
    Ok(Json(DatasetPage {
        items: rows.into_iter().map(Dataset::from).collect(),
        next_cursor,
    }))
}

/// A multipart form part of the upload, as the client sent it.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)] // documentation of the form
pub struct UploadForm {
    /// One `.csv` (`frame,du,dv` flows or `distance_m,peak` curve) or `.npy` (uint8/uint16,
    /// shape (T, H, W)) file, or a Photron `.cih`/`.cihx` file and its `.mraw`, as parts
    /// with file names.
    #[schema(value_type = String, format = Binary)]
    file: Vec<u8>,
}

/// Upload a dataset.
#[utoipa::path(post, path = "/v1/datasets", tag = "datasets",
    request_body(content = UploadForm, content_type = "multipart/form-data"),
    responses(
        (status = 201, description = "Stored", body = Dataset,
         headers(("Location" = String, description = "The dataset's URL"))),
        (status = 401, body = ErrorBody), (status = 413, body = ErrorBody),
        (status = 415, description = "Not multipart/form-data", body = ErrorBody),
        (status = 422, description = "The files are not a dataset occsim reads", body = ErrorBody)),
    security((), ("bearer" = [])))]
pub async fn upload_dataset(
    State(state): State<AppState>,
    multipart: std::result::Result<Multipart, MultipartRejection>,
) -> Result<Response> {
    let multipart = multipart.map_err(|e| {
        Error::UnsupportedMediaType(format!(
            "upload the files as multipart/form-data, one part per file (curl -F \
             file=@flows.csv), not as a raw body; the request was refused as: {}",
            e.body_text()
        ))
    })?;
    let id = new_id();
    let dir = state.queue.config.data_dir.join(&id);
    tokio::fs::create_dir_all(&dir)
        .await
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    let limit = state.queue.config.max_upload_bytes;
    let stored = match receive(multipart, &dir, limit).await {
        Ok(parts) => check(parts).await,
        Err(e) => Err(e),
    };
    let row = match stored {
        Ok((format, filename, path, bytes, details)) => new_row(
            id.clone(),
            format,
            filename,
            bytes,
            path.display().to_string(),
            details,
        ),
        Err(e) => {
            let _ = tokio::fs::remove_dir_all(&dir).await;
            return Err(e);
        }
    };
    if let Err(e) = state.queue.store.insert_dataset(&row).await {
        let _ = tokio::fs::remove_dir_all(&dir).await;
        return Err(e.into());
    }
    tracing::info!(dataset_id = %id, format = %row.format, bytes = row.bytes, "dataset stored");
    let location = format!("/v1/datasets/{id}");
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(Dataset::from(row)),
    )
        .into_response())
}

/// One received file: the kind its name says, the client's name, where we wrote it, its size.
struct Part {
    ext: &'static str,
    filename: String,
    path: PathBuf,
    bytes: i64,
}

const EXTENSIONS: [&str; 5] = ["csv", "npy", "cih", "cihx", "mraw"];

/// Streams every part to a file of ours named by its extension only (the client's name never
/// becomes a path).
async fn receive(mut multipart: Multipart, dir: &Path, limit: usize) -> Result<Vec<Part>> {
    let mut parts: Vec<Part> = Vec::new();
    let multipart_error = |e: axum::extract::multipart::MultipartError| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            Error::TooLarge { limit }
        } else {
            Error::bad_request("invalid_multipart", "", e.body_text())
        }
    };
    while let Some(mut field) = multipart.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or("file").to_string();
        let filename = field.file_name().unwrap_or("").to_string();
        let lower = filename.to_ascii_lowercase();
        let ext = EXTENSIONS
            .into_iter()
            .find(|e| lower.ends_with(&format!(".{e}")))
            .ok_or_else(|| {
                // Like every other upload that is not a dataset occsim reads: 422, naming the part.
                Error::Invalid(crate::spec::SpecError::new(
                    &name,
                    format!(
                        "a part needs a file name ending in .csv, .npy, .cih, .cihx or .mraw; got '{}'",
                        super::extract::truncate(&filename, 80)
                    ),
                ))
            })?;
        if parts.iter().any(|p| p.ext == ext) {
            return Err(Error::Invalid(crate::spec::SpecError::new(
                &name,
                format!("more than one .{ext} file in one upload"),
            )));
        }
        let path = dir.join(format!("data.{ext}"));
        let mut file = tokio::fs::File::create(&path)
            .await
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", path.display()))?;
        let mut bytes = 0i64;
        while let Some(chunk) = field.chunk().await.map_err(multipart_error)? {
            bytes += chunk.len() as i64;
            file.write_all(&chunk)
                .await
                .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
        }
        file.sync_all()
            .await
            .map_err(|e| anyhow::anyhow!("cannot sync {}: {e}", path.display()))?;
        parts.push(Part {
            ext,
            filename,
            path,
            bytes,
        });
    }
    Ok(parts)
}

type Checked = (&'static str, String, PathBuf, i64, Value);

/// Decides what the parts are and checks they read as such.
async fn check(parts: Vec<Part>) -> Result<Checked> {
    let invalid = |message: String| Error::Invalid(crate::spec::SpecError::new("file", message));
    let exts: Vec<&str> = parts.iter().map(|p| p.ext).collect();
    let total: i64 = parts.iter().map(|p| p.bytes).sum();
    let mut parts = parts;
    match exts.as_slice() {
        ["csv"] | ["npy"] => {
            let part = parts.remove(0);
            let path = part.path.clone();
            let filename = part.filename.clone();
            let details = tokio::task::spawn_blocking(move || {
                if part.ext == "csv" {
                    check_csv(&part.path)
                } else {
                    check_npy(&part.path)
                }
            })
            .await
            .map_err(|e| anyhow::anyhow!("upload check panicked: {e}"))?
            .map_err(invalid)?;
            let format = if exts[0] == "csv" { "csv" } else { "npy" };
            Ok((format, filename, path, total, details))
        }
        _ if exts.len() == 2
            && exts.contains(&"mraw")
            && (exts.contains(&"cih") || exts.contains(&"cihx")) =>
        {
            let header = parts
                .iter()
                .find(|p| p.ext != "mraw")
                .expect("matched above");
            let raw = parts
                .iter()
                .find(|p| p.ext == "mraw")
                .expect("matched above");
            if raw.bytes == 0 {
                return Err(invalid("the .mraw file is empty".into()));
            }
            let bytes = tokio::fs::read(&header.path)
                .await
                .map_err(|e| anyhow::anyhow!("cannot read the upload: {e}"))?;
            // The reader's own parser: a .cihx is a binary preamble then XML, a .cih text.
            let parsed = crate::measure::photron::parse_header(&bytes, &header.filename)
                .map_err(|e| invalid(e.to_string()))?;
            // Exactly the frames the header promises, as the jobs' reader requires.
            crate::measure::frames::check_data_len(
                &raw.filename,
                raw.bytes as u64,
                parsed.frame_bytes(),
                parsed.frames,
            )
            .map_err(|e| invalid(e.to_string()))?;
            let details = json!({
                "header": header.ext,
                "mraw_bytes": raw.bytes,
                "width_px": parsed.width_px,
                "height_px": parsed.height_px,
                "frames": parsed.frames,
                "storage_bits": parsed.storage_bits,
                "record_rate_hz": parsed.record_rate_hz,
            });
            Ok((
                "photron",
                header.filename.clone(),
                header.path.clone(),
                total,
                details,
            ))
        }
        [] => Err(invalid("the upload has no file part".into())),
        _ => Err(invalid(format!(
            "upload one .csv, one .npy, or a .cih/.cihx file with its .mraw; got .{}",
            exts.join(", .")
        ))),
    }
}

/// A flow series (`frame,du,dv`) or a peak curve (`distance_m,peak`), read in full.
fn check_csv(path: &Path) -> std::result::Result<Value, String> {
    use crate::measure::csv::{read_flow_series, read_peaks};
    let open = || {
        std::fs::File::open(path)
            .map(std::io::BufReader::new)
            .map_err(|e| format!("cannot read the upload: {e}"))
    };
    match read_flow_series(open()?, "the CSV") {
        Ok(m) => Ok(json!({
            "content": "flows",
            "rows": m.flows.du.len(),
            "speed_kmh": m.speed_kmh.is_some(),
        })),
        Err(flow_error) => match read_peaks(open()?, "the CSV") {
            Ok(peaks) => Ok(json!({"content": "peaks", "rows": peaks.len()})),
            Err(peak_error) => {
                // Report the error of the kind the header asks for.
                let mut first = String::new();
                std::io::BufRead::read_line(&mut open()?, &mut first).ok();
                let header = first.trim_start_matches('\u{feff}').trim_start();
                if header.starts_with("distance_m") {
                    Err(format!(
                        "not a valid peak curve (distance_m,peak): {peak_error}"
                    ))
                } else if header.starts_with("frame") {
                    Err(format!(
                        "not a valid flow series (frame,du,dv): {flow_error}"
                    ))
                } else {
                    Err(format!(
                        "not a flow series (frame,du,dv) nor a peak curve (distance_m,peak): \
                         {flow_error}"
                    ))
                }
            }
        },
    }
}

/// A NumPy array of uint8 or uint16 frames, shape (T, H, W), C order, complete: checked by
/// the reader the jobs use, so the upload accepts exactly what a job can read.
fn check_npy(path: &Path) -> std::result::Result<Value, String> {
    use crate::measure::frames::FrameSource;
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read the upload: {e}"))?;
    let reader = crate::measure::npy::NpyReader::new(std::io::BufReader::new(file), "the .npy")
        .map_err(|e| e.to_string())?;
    let info = reader.info();
    Ok(json!({
        "dtype": if info.bit_depth <= 8 { "uint8" } else { "uint16" },
        "shape": [info.frames, info.height_px, info.width_px],
    }))
}

/// A dataset's metadata.
#[utoipa::path(get, path = "/v1/datasets/{id}", tag = "datasets",
    params(("id" = String, Path, description = "Dataset id")),
    responses((status = 200, body = Dataset), (status = 400, body = ErrorBody), (status = 404, body = ErrorBody)))]
pub async fn get_dataset(
    State(state): State<AppState>,
    ResourceId(id): ResourceId,
) -> Result<Json<Dataset>> {
    let row = state.queue.store.dataset(&id).await?;
    row.map(|r| Json(r.into())).ok_or(Error::NotFound {
        what: "dataset",
        id,
    })
}

/// Delete a dataset no queued or running job reads.
#[utoipa::path(delete, path = "/v1/datasets/{id}", tag = "datasets",
    params(("id" = String, Path, description = "Dataset id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Unfinished jobs read it", body = ErrorBody)),
    security((), ("bearer" = [])))]
pub async fn delete_dataset(
    State(state): State<AppState>,
    ResourceId(id): ResourceId,
) -> Result<StatusCode> {
    match state.queue.store.delete_dataset(&id).await? {
        DeleteOutcome::Deleted { path } => {
            if let Some(dir) = Path::new(&path).parent() {
                if let Err(e) = tokio::fs::remove_dir_all(dir).await {
                    tracing::warn!(dataset_id = %id, error = %e, "cannot remove the dataset's files");
                }
            }
            tracing::info!(dataset_id = %id, "dataset deleted");
            Ok(StatusCode::NO_CONTENT)
        }
        DeleteOutcome::NotFound => Err(Error::NotFound {
            what: "dataset",
            id,
        }),
        DeleteOutcome::InUse(n) => Err(Error::Conflict(format!(
            "dataset {id} is read by {n} queued or running job(s); cancel them or wait"
        ))),
    }
}

/// The file in the data directory naming the database whose uploads it holds: its id
/// ([`Store::instance_id`]) on the first line, the database's canonical path when it was
/// first served on the second.
pub const OWNER_MARKER: &str = ".occsim-database";

/// Marks `data_dir` as this database's, or refuses it when another database's uploads are
/// there: the left-over sweep would take them for this one's interrupted uploads (two
/// databases in one folder share the default `datasets/`). Servers of one database may share
/// it. Returns whether the left-over sweep may run: not in a directory from before markers
/// that holds uploads this database does not name (it stays unmarked), nor for a database
/// served from another path than the marker's (a copy of the database has its id).
pub async fn claim_data_dir(store: &Store, data_dir: &Path, db: &Path) -> anyhow::Result<bool> {
    use anyhow::Context;
    let id = store.instance_id().await?;
    let db_path = tokio::fs::canonicalize(db)
        .await
        .unwrap_or_else(|_| db.to_path_buf())
        .display()
        .to_string();
    let marker = data_dir.join(OWNER_MARKER);
    let content = format!("{id}\n{db_path}\n");
    // Twice at most: a marker another server links between our read and our link is read.
    for _ in 0..2 {
        match tokio::fs::read_to_string(&marker).await {
            Ok(text) => {
                let mut lines = text.lines().map(str::trim);
                let (owner, first_path) = (lines.next(), lines.next().unwrap_or("?"));
                if owner != Some(id.as_str()) {
                    anyhow::bail!(
                        "the data directory {} holds the uploads of another database (first \
                         served from {first_path}, says {}): give {} its own --data-dir",
                        data_dir.display(),
                        marker.display(),
                        db.display()
                    );
                }
                if first_path != db_path {
                    tracing::warn!(
                        data_dir = %data_dir.display(), marker_path = first_path, db = %db_path,
                        "this database (or a copy of it) is served from another path than the \
                         one its data directory names: left-over uploads are not removed; if it \
                         was moved, delete the marker to adopt the directory here"
                    );
                    return Ok(false);
                }
                return Ok(true);
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", marker.display())),
        }
        let known = store.dataset_ids().await?;
        let mut unknown = 0;
        let mut entries = tokio::fs::read_dir(data_dir).await?;
        while let Some(entry) = entries.next_entry().await? {
            let name = entry.file_name().to_string_lossy().into_owned();
            if id_time_ms(&name).is_some() && !known.contains(&name) {
                unknown += 1;
            }
        }
        if unknown > 0 {
            tracing::warn!(
                data_dir = %data_dir.display(), unknown,
                "the data directory has no owner marker and holds uploads this database does not \
                 name (another database's, or left-overs from before markers): it is not marked \
                 and nothing is removed; give each database its own --data-dir, or remove those \
                 directories to adopt it"
            );
            return Ok(false);
        }
        // Written whole under a name of this process's own, then linked into place: a reader
        // never sees a partial marker, and of two databases starting at once only one links.
        let draft = data_dir.join(format!(
            "{OWNER_MARKER}.{}.{}",
            std::process::id(),
            new_id()
        ));
        tokio::fs::write(&draft, &content)
            .await
            .with_context(|| format!("cannot write {}", draft.display()))?;
        let linked = tokio::fs::hard_link(&draft, &marker).await;
        let _ = tokio::fs::remove_file(&draft).await;
        match linked {
            Ok(()) => return Ok(true),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            // A filesystem without hard links: created in place, refusing an existing one.
            Err(_) => {
                use tokio::io::AsyncWriteExt;
                match tokio::fs::OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(&marker)
                    .await
                {
                    Ok(mut f) => {
                        f.write_all(content.as_bytes()).await?;
                        f.sync_all().await?;
                        return Ok(true);
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                    Err(e) => {
                        return Err(e).with_context(|| format!("cannot write {}", marker.display()))
                    }
                }
            }
        }
    }
    anyhow::bail!("cannot settle which database owns {}", marker.display())
}

/// How long an upload directory without a dataset row must have been left alone to count as
/// left over: an upload in flight (on this server or another sharing the data directory)
/// writes to it.
const ORPHAN_AGE: std::time::Duration = std::time::Duration::from_secs(3600);

/// Removes the upload directories no dataset row names, which a server killed mid-upload (or
/// a delete whose file removal failed) leaves behind: only directories named as our ids, from
/// ids over [`ORPHAN_AGE`] old, whose files have not changed for as long. An entry it cannot
/// read is left as it is, with a warning. Returns how many were removed.
pub async fn remove_orphan_uploads(store: &Store, data_dir: &Path) -> anyhow::Result<usize> {
    let known = store.dataset_ids().await?;
    let mut removed = 0;
    let mut entries = tokio::fs::read_dir(data_dir).await?;
    while let Some(entry) = entries.next_entry().await? {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(created_ms) = id_time_ms(&name) else {
            continue;
        };
        if known.contains(&name) || now_ms() - created_ms < ORPHAN_AGE.as_millis() as i64 {
            continue;
        }
        let path = entry.path();
        match left_alone_for(&path).await {
            Ok(Some(idle)) if idle >= ORPHAN_AGE => {}
            Ok(_) => continue,
            Err(e) => {
                tracing::warn!(dir = %path.display(), error = %e, "cannot read a directory in the data directory");
                continue;
            }
        }
        match tokio::fs::remove_dir_all(&path).await {
            Ok(()) => removed += 1,
            Err(e) => tracing::warn!(dir = %path.display(), error = %e,
                "cannot remove a left-over upload directory"),
        }
    }
    Ok(removed)
}

/// How long since `dir` or a file in it last changed; None when `dir` is not a directory.
async fn left_alone_for(dir: &Path) -> std::io::Result<Option<std::time::Duration>> {
    let meta = tokio::fs::symlink_metadata(dir).await?;
    if !meta.is_dir() {
        return Ok(None);
    }
    let mut latest = meta.modified()?;
    let mut files = tokio::fs::read_dir(dir).await?;
    while let Some(file) = files.next_entry().await? {
        latest = latest.max(file.metadata().await?.modified()?);
    }
    Ok(Some(latest.elapsed().unwrap_or_default()))
}
