//! What each job kind computes, on top of the pure modules. The same `execute` serves
//! `occsim run` and the service's workers; they differ only in the [`JobContext`] they pass
//! (where measured data may come from, and the progress-and-cancel handle).

pub mod audit;
pub mod calibrate;
pub mod design;
pub mod illumination;
pub mod illumination_audit;
pub mod queue;
pub mod schema;
pub mod shard;
pub mod simulate;
pub mod sweep;
pub mod track;

use std::path::PathBuf;

use serde_json::Value;

use crate::progress::{Cancelled, Progress};
use crate::spec::{JobSpec, Source, SpecError};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JobError {
    /// The spec or its data is wrong: exit 2, HTTP 4xx, never retried.
    #[error(transparent)]
    Invalid(#[from] SpecError),
    #[error("cancelled")]
    Cancelled,
    /// Anything else (I/O, a bug): exit 1.
    #[error("{0}")]
    Failed(String),
}

impl From<Cancelled> for JobError {
    fn from(_: Cancelled) -> Self {
        JobError::Cancelled
    }
}

/// Where a job's measured-data sources live. The CLI allows local files; the service maps
/// dataset ids to its own files and refuses client paths.
pub trait DataSources: Sync {
    /// The local file behind `source`, named at `field` in the spec for errors.
    fn resolve(&self, source: &Source, field: &str) -> Result<PathBuf, JobError>;
}

/// A character or block device, or a socket: nothing to read to its end as a record.
pub fn is_device(t: &std::fs::FileType) -> bool {
    use std::os::unix::fs::FileTypeExt;
    t.is_char_device() || t.is_block_device() || t.is_socket()
}

/// A job kind with its article, for messages: "a sweep", "an illumination".
pub fn a_kind(kind: &str) -> String {
    let article = if kind.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    };
    format!("{article} {kind}")
}

/// `occsim run`: `{"file": path}` is a local file; datasets live on a server.
pub struct LocalFiles;

impl DataSources for LocalFiles {
    fn resolve(&self, source: &Source, field: &str) -> Result<PathBuf, JobError> {
        match source {
            // Said here, before any reader: where a relative path was looked for.
            Source::File(p) if !p.exists() => {
                let from = if p.is_relative() {
                    let cwd = std::env::current_dir()
                        .map_or_else(|_| "?".into(), |d| d.display().to_string());
                    format!(" (a relative path is read from the current directory, {cwd})")
                } else {
                    String::new()
                };
                Err(SpecError::new(field, format!("{}: no such file or directory{from}", p.display())).into())
            }
            // A device may never end (/dev/zero): a record is a file, a folder of frames or
            // a pipe.
            Source::File(p) if p.metadata().is_ok_and(|m| is_device(&m.file_type())) => {
                Err(SpecError::new(
                    field,
                    format!(
                        "{}: a device, not a file or a folder of frames (a device is not read \
                         as a record)",
                        p.display()
                    ),
                )
                .into())
            }
            Source::File(p) => Ok(p.clone()),
            Source::Dataset(id) => Err(SpecError::new(
                field,
                format!("dataset '{id}' lives on an occsim server; in `occsim run` give {{\"file\": \"path\"}}"),
            )
            .into()),
        }
    }
}

pub struct JobContext<'a> {
    pub sources: &'a dyn DataSources,
    pub progress: &'a Progress,
}

/// Runs a validated job to its result JSON.
pub fn execute(spec: &JobSpec, ctx: &JobContext) -> Result<Value, JobError> {
    execute_logged(spec, ctx, None)
}

/// [`execute`], with a sweep resuming from and recording to `points` (other kinds ignore it).
pub fn execute_logged(
    spec: &JobSpec,
    ctx: &JobContext,
    points: Option<&dyn sweep::PointLog>,
) -> Result<Value, JobError> {
    let value = match spec {
        JobSpec::Simulate(s) => to_json(&simulate::run(s, ctx)?),
        JobSpec::Track(s) => to_json(&track::run(s, ctx)?),
        JobSpec::Sweep(s) => to_json(&sweep::run_resumable(s, ctx, points)?),
        JobSpec::Illumination(s) => to_json(&illumination::run(s)),
        JobSpec::Calibrate(s) => to_json(&calibrate::run(s, ctx)?),
        JobSpec::Design(s) => to_json(&design::run(s, ctx)?),
        JobSpec::Audit(s) => to_json(&audit::run(s, ctx)?),
        JobSpec::IlluminationAudit(s) => to_json(&illumination_audit::run(s, ctx)?),
    };
    ctx.progress.set(1.0);
    Ok(value)
}

fn to_json<T: serde::Serialize>(t: &T) -> Value {
    // Results hold only numbers, strings and maps: serialisation cannot fail.
    serde_json::to_value(t).expect("results serialise")
}

/// How errors name a measured source: a local file by its path, a dataset by its id (never
/// by the server's path).
pub fn source_name(source: &Source) -> String {
    match source {
        Source::File(p) => p.display().to_string(),
        Source::Dataset(id) => format!("dataset '{id}'"),
    }
}

/// Opens a measured peak-vs-distance curve.
pub fn load_peaks(
    ctx: &JobContext,
    source: &Source,
    field: &str,
) -> Result<Vec<crate::measure::csv::PeakSample>, JobError> {
    let path = ctx.sources.resolve(source, field)?;
    let name = source_name(source);
    let file = std::fs::File::open(&path)
        .map_err(|e| SpecError::new(field, format!("cannot open {name}: {e}")))?;
    crate::measure::csv::read_peaks(std::io::BufReader::new(file), &name)
        .map_err(|e| SpecError::new(field, e.to_string()).into())
}

/// Opens a measured flow series recorded at `fps`.
pub fn load_flows(
    ctx: &JobContext,
    source: &Source,
    field: &str,
    fps: f64,
) -> Result<crate::physics::motion::Flows, JobError> {
    load_flow_series(ctx, source, field, fps).map(|m| m.flows)
}

/// Opens a measured flow series recorded at `fps` with its speed column, if it has one; a
/// `t_s` column that says another frame rate is refused.
pub fn load_flow_series(
    ctx: &JobContext,
    source: &Source,
    field: &str,
    fps: f64,
) -> Result<crate::measure::csv::MeasuredFlows, JobError> {
    let path = ctx.sources.resolve(source, field)?;
    let name = source_name(source);
    let file = std::fs::File::open(&path)
        .map_err(|e| SpecError::new(field, format!("cannot open {name}: {e}")))?;
    let m = crate::measure::csv::read_flow_series(std::io::BufReader::new(file), &name)
        .map_err(|e| SpecError::new(field, e.to_string()))?;
    m.check_frame_rate(fps)
        .map_err(|e| SpecError::new(field, format!("{name}: {e}")))?;
    Ok(m)
}
