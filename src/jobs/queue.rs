//! The service's side of jobs: admission (validate, refuse client paths, cap the cost, enqueue)
//! and the workers (claim with a lease, compute on the rayon pool, finish fenced by attempt).
//!
//! The database is the queue: a job is durable from its 202 on, and whatever dies mid-run is
//! found again by its expired lease. Workers are tokio tasks that only wait; the computing
//! happens on a rayon pool of their own, so the API stays responsive while every core works.

use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use serde_json::Value;
use tokio::sync::{oneshot, watch, Notify};
use tracing::{info, warn, Instrument};

use super::sweep::{PointLog, PointResult};
use super::{execute_logged, DataSources, JobContext, JobError};
use crate::config::Config;
use crate::progress::Progress;
use crate::spec::{join, parse_job, JobSpec, Source, SpecError};
use crate::store::jobs::Insert;
use crate::store::jobs::{Claimed, KeyFigures, NewJob, Outcome};
use crate::store::{new_id, Store};

/// What the workers are told to do; `watch` so every worker sees the latest phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Running,
    /// SIGTERM: claim nothing more, let running jobs finish.
    Draining,
    /// The grace period is over: stop running jobs and put them back in the queue.
    Stop,
}

#[derive(Debug, thiserror::Error)]
pub enum SubmitError {
    #[error(transparent)]
    Invalid(SpecError),
    #[error("the queue is full ({0} jobs queued)")]
    QueueFull(i64),
    #[error(transparent)]
    Store(#[from] sqlx::Error),
}

/// Admission and the worker loop share this; cheap to clone.
#[derive(Clone)]
pub struct Queue {
    pub store: Store,
    pub config: Arc<Config>,
    /// Wakes one idle worker when a job is queued, so none waits out its poll interval.
    wake: Arc<Notify>,
    /// Separate from tokio's threads: models never block the runtime.
    pool: Arc<rayon::ThreadPool>,
    /// One thread, below the API's priority like the model pool but not queued behind its
    /// models: a claimed job's preparation (see [`Queue::prepare`]).
    prepare: Arc<rayon::ThreadPool>,
}

impl Queue {
    pub fn new(store: Store, config: Arc<Config>) -> anyhow::Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(config.workers)
            .thread_name(|i| format!("occsim-worker-{i}"))
            .start_handler(|_| lower_priority())
            .build()?;
        let prepare = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(|_| "occsim-prepare".into())
            .start_handler(|_| lower_priority())
            .build()?;
        Ok(Self {
            store,
            config,
            wake: Arc::new(Notify::new()),
            pool: Arc::new(pool),
            prepare: Arc::new(prepare),
        })
    }

    /// Validates and enqueues a job spec; returns its id.
    pub async fn submit(&self, spec: Value) -> Result<(String, &'static str), SubmitError> {
        // A sweep's spec resolves every point, a few hundred ms for a big one: not on an
        // async thread, where it would stall the other requests that thread serves.
        let (spec, parsed) = if spec.get("kind").and_then(Value::as_str) == Some("sweep") {
            tokio::task::spawn_blocking(move || {
                let parsed = parse_job(&spec);
                (spec, parsed)
            })
            .await
            .map_err(|e| sqlx::Error::Protocol(format!("checking the spec failed: {e}")))?
        } else {
            let parsed = parse_job(&spec);
            (spec, parsed)
        };
        let parsed = parsed.map_err(SubmitError::Invalid)?;
        // After parsing, so that a `file` under a field the kind does not have is refused as
        // the unknown field it is.
        let sources = sources_in(&spec);
        if let Some((field, _)) = sources.iter().find(|(_, s)| matches!(s, Source::File(_))) {
            return Err(SubmitError::Invalid(SpecError::new(
                field.clone(),
                "the server never reads a client's file path; upload the data with \
                 POST /v1/datasets and name it as {\"dataset\": \"<id>\"}",
            )));
        }
        let (field, frames) = cost_frames(&parsed);
        if frames > self.config.max_job_frames {
            return Err(SubmitError::Invalid(SpecError::new(
                field,
                format!(
                    "this job would simulate {frames} frames; this server allows at most {} \
                     per job (split it into smaller jobs)",
                    self.config.max_job_frames
                ),
            )));
        }
        let mut datasets = Vec::new();
        for (field, source) in &sources {
            if let Source::Dataset(id) = source {
                let Some(row) = self.store.dataset(id).await? else {
                    return Err(SubmitError::Invalid(unknown_dataset(field, id)));
                };
                check_dataset_kind(&parsed, field, &row).map_err(SubmitError::Invalid)?;
                check_dataset_size(&parsed, field, &row).map_err(SubmitError::Invalid)?;
                if let Some(frames) = dataset_cost_frames(&parsed, &row) {
                    if frames > self.config.max_job_frames {
                        let runs = match parsed {
                            JobSpec::Calibrate(_) => format!("{CALIBRATE_RUNS}"),
                            _ => format!("null_simulations + {AUDIT_EXTRA_RUNS}"),
                        };
                        return Err(SubmitError::Invalid(SpecError::new(
                            field.clone(),
                            format!(
                                "this job would simulate about {frames} frames (the dataset's \
                                 record about {runs} times); this server allows at most {} per \
                                 job (use a part of the record)",
                                self.config.max_job_frames
                            ),
                        )));
                    }
                }
                datasets.push(id.clone());
            }
        }
        let id = new_id();
        let job = NewJob {
            id: &id,
            kind: parsed.kind(),
            spec: &spec.to_string(),
            datasets: &datasets,
        };
        match self.store.insert_job(&job, self.config.max_queued).await {
            Ok(Insert::Queued) => {}
            Ok(Insert::QueueFull) => return Err(SubmitError::QueueFull(self.config.max_queued)),
            // A dataset deleted between the check above and the insert.
            Ok(Insert::DatasetGone(id)) => {
                let field = sources
                    .iter()
                    .find(|(_, s)| matches!(s, Source::Dataset(d) if *d == id))
                    .map(|(f, _)| f.clone())
                    .unwrap_or_default();
                return Err(SubmitError::Invalid(SpecError::new(
                    field,
                    format!("dataset '{id}' was deleted while this job was being submitted"),
                )));
            }
            Err(e) => return Err(e.into()),
        }
        self.wake.notify_one();
        Ok((id, parsed.kind()))
    }

    /// Runs the worker loops until `phase` says stop and every running job is done or
    /// released. Re-queues expired leases before it starts and while it runs.
    pub async fn run_workers(&self, phase: watch::Receiver<Phase>) {
        self.requeue_expired().await;
        let mut tasks = tokio::task::JoinSet::new();
        for n in 0..self.config.workers {
            let queue = self.clone();
            let phase = phase.clone();
            tasks.spawn(async move { queue.worker(n, phase).await });
        }
        let reaper = {
            let queue = self.clone();
            let mut phase = phase.clone();
            tokio::spawn(async move {
                while *phase.borrow() == Phase::Running {
                    tokio::select! {
                        _ = tokio::time::sleep(queue.config.lease / 2) => queue.requeue_expired().await,
                        _ = phase.changed() => {}
                    }
                }
            })
        };
        while tasks.join_next().await.is_some() {}
        reaper.abort();
    }

    async fn requeue_expired(&self) {
        match self.store.requeue_expired(self.config.max_attempts).await {
            Ok((0, 0)) => {}
            Ok((requeued, failed)) => {
                info!(requeued, failed, "recovered jobs whose lease expired");
                if requeued > 0 {
                    self.wake.notify_waiters();
                }
            }
            Err(e) => warn!(error = %e, "cannot re-queue expired jobs"),
        }
    }

    async fn worker(&self, n: usize, mut phase: watch::Receiver<Phase>) {
        while *phase.borrow() == Phase::Running {
            match self.store.claim(self.config.lease.as_millis() as i64).await {
                Ok(Some(job)) => {
                    let span = tracing::info_span!("job", job_id = %job.id, attempt = job.attempt);
                    self.run_claimed(job, phase.clone()).instrument(span).await;
                }
                Ok(None) => {
                    tokio::select! {
                        _ = self.wake.notified() => {}
                        _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                        _ = phase.changed() => {}
                    }
                }
                Err(e) => {
                    warn!(worker = n, error = %e, "cannot claim a job; retrying");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
            }
        }
    }

    /// One run of a claimed job: compute, heartbeat meanwhile, finish fenced by attempt.
    async fn run_claimed(&self, job: Claimed, mut phase: watch::Receiver<Phase>) {
        let (point_tx, mut point_rx) = tokio::sync::mpsc::unbounded_channel();
        // The lease is renewed while the job is prepared: a big sweep's spec and its stored
        // points take seconds on a loaded machine, longer than a short lease.
        let Some(prepared) = self
            .keeping_lease(&job, self.prepared(&job, point_tx))
            .await
        else {
            return;
        };
        let (spec, sources, point_log) = match prepared {
            Prepared::Ready(ready) => *ready,
            Prepared::Invalid(e) => {
                self.finish(&job, failed(&JobError::Invalid(e))).await;
                return;
            }
            Prepared::LeftToLease => return,
        };
        info!(
            kind = spec.kind(),
            resumed_points = point_log.as_ref().map(|l| l.finished.len()),
            "job started"
        );
        let started = std::time::Instant::now();
        let progress = Progress::new();
        let (tx, mut rx) = oneshot::channel();
        // Set when the pool takes the job up: until then (the pool busy with another job's
        // models) a cancel or a shutdown ends this run at once, without waiting for a thread.
        let taken_up = Arc::new(std::sync::atomic::AtomicBool::new(false));
        {
            let progress = progress.clone();
            let taken_up = taken_up.clone();
            self.pool.spawn(move || {
                taken_up.store(true, std::sync::atomic::Ordering::SeqCst);
                if progress.is_cancelled() {
                    let _ = tx.send(Ok(Err(JobError::Cancelled)));
                    return;
                }
                let ctx = JobContext {
                    sources: &sources,
                    progress: &progress,
                };
                let log = point_log.as_ref().map(|l| l as &dyn PointLog);
                // A panic is a bug in a model: fail this job, keep the worker.
                let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| {
                    execute_logged(&spec, &ctx, log).map(|value| {
                        let figures = KeyFigures::of(&value);
                        // Serialised here, on the pool: a result can be megabytes of JSON,
                        // and writing it on a tokio thread would stall the requests that
                        // thread serves. A sweep's points are stored already (the log sent
                        // each one): its result is kept without them and read back with them.
                        if log.is_some() {
                            let (head, points) = crate::jobs::sweep::without_points(value);
                            (head, figures, Some(points))
                        } else {
                            (value.to_string(), figures, None)
                        }
                    })
                }));
                let _ = tx.send(outcome);
            });
        }
        let lease_ms = self.config.lease.as_millis() as i64;
        let mut tick = tokio::time::interval(self.config.progress_interval);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut released = false;
        let mut lost = false;
        // Finished sweep points not yet stored; written with each heartbeat.
        let mut points: Vec<(usize, String)> = Vec::new();
        let mut points_open = true;
        let waiting = || !taken_up.load(std::sync::atomic::Ordering::SeqCst);
        // A client's cancel ends the run without waiting for the pool task: a pool thread
        // waiting on this job's work may have stolen another job's and cannot return before
        // that is done. The task sees the cancel at its next check and its outcome is dropped.
        let mut cancel_asked = false;
        let outcome = loop {
            if progress.is_cancelled() && (waiting() || cancel_asked) {
                // The pool task, when it starts, sees the cancel and returns at once.
                break Ok(Ok(Err(JobError::Cancelled)));
            }
            tokio::select! {
                outcome = &mut rx => break outcome,
                point = point_rx.recv(), if points_open => match point {
                    Some(p) => points.push(p),
                    None => points_open = false,
                },
                _ = tick.tick() => {
                    if !self.store_points(&job, &mut points).await {
                        lost = true;
                        progress.cancel();
                    }
                    match self.store.heartbeat(&job.id, job.attempt, Some(progress.fraction()), lease_ms).await {
                        Ok(Some(true)) => {
                            cancel_asked = true;
                            progress.cancel();
                        }
                        Ok(Some(false)) => {}
                        Ok(None) => {
                            warn!("lost the job's lease (it was re-queued); stopping this run");
                            lost = true;
                            progress.cancel();
                        }
                        Err(e) => warn!(error = %e, "cannot write progress"),
                    }
                }
                Ok(()) = phase.changed(), if !released => {
                    if *phase.borrow() == Phase::Stop {
                        released = true;
                        progress.cancel();
                    }
                }
            }
        };
        let elapsed_s = started.elapsed().as_secs_f64();
        if lost {
            return;
        }
        // The points finished since the last heartbeat: kept even when the run was stopped,
        // so the next run does not compute them again.
        while let Ok(p) = point_rx.try_recv() {
            points.push(p);
        }
        if !self.store_points(&job, &mut points).await {
            warn!("lost the job's lease (it was re-queued); dropping this run's outcome");
            return;
        }
        // Outer: the pool dropped the sender (cannot happen unless it panicked); inner: a
        // panic in the model. Both are bugs: fail the job, keep the worker.
        let Ok(Ok(result)) = outcome else {
            tracing::error!("the job panicked");
            let outcome = Outcome::Failed {
                code: "internal".into(),
                message:
                    "the computation failed unexpectedly (a bug in occsim; please report the spec)"
                        .into(),
                field: None,
            };
            self.finish(&job, outcome).await;
            return;
        };
        let outcome = match result {
            Ok((result, figures, sweep_points)) => Outcome::Succeeded {
                result,
                figures,
                sweep_points,
            },
            // A client's cancel seen while shutting down is a cancel, not a release.
            Err(JobError::Cancelled) if released && !cancel_asked => {
                match self.store.release(&job.id, job.attempt).await {
                    Ok(_) => info!("shutting down: job put back in the queue"),
                    Err(e) => warn!(error = %e, "cannot release the job; its lease will expire"),
                }
                return;
            }
            Err(JobError::Cancelled) => Outcome::Cancelled,
            Err(e) => failed(&e),
        };
        let status = match &outcome {
            Outcome::Succeeded { .. } => "succeeded",
            Outcome::Failed { .. } => "failed",
            Outcome::Cancelled => "cancelled",
        };
        self.finish(&job, outcome).await;
        info!(status, elapsed_s, "job finished");
    }

    /// Writes the outcome, retrying a busy database a few times; if it still fails the lease
    /// expires and the job runs again (its result is deterministic).
    async fn finish(&self, job: &Claimed, outcome: Outcome) {
        for delay_ms in [50, 200, 1000, 3000] {
            match self.store.finish(&job.id, job.attempt, &outcome).await {
                Ok(true) => return,
                Ok(false) => {
                    warn!("the job was taken over by another run; dropping this outcome");
                    return;
                }
                Err(e) => {
                    warn!(error = %e, "cannot record the job's outcome; retrying");
                    tokio::time::sleep(Duration::from_millis(delay_ms)).await;
                }
            }
        }
        tracing::error!("gave up recording the job's outcome; its lease will expire");
    }

    /// The sweep's points stored by earlier runs, and a log that sends new ones to `tx`.
    async fn sweep_log(
        &self,
        job: &Claimed,
        points_total: usize,
        tx: tokio::sync::mpsc::UnboundedSender<(usize, String)>,
    ) -> sqlx::Result<ServerPointLog> {
        self.store.start_sweep(&job.id, points_total).await?;
        let stored = self.store.sweep_points(&job.id).await?;
        // Off the async threads, like the spec: a resumed sweep may hold many thousands.
        let parse = move || {
            stored
                .into_iter()
                .filter_map(|p| match serde_json::from_str::<PointResult>(&p.result) {
                    Ok(point) => Some(point),
                    Err(e) => {
                        // Recomputing a point is always safe; a wrong one never is.
                        warn!(index = p.point_index, error = %e, "ignoring an unreadable stored point");
                        None
                    }
                })
                .collect()
        };
        let finished = self
            .prepare(parse)
            .await
            .map_err(|e| sqlx::Error::Protocol(format!("reading stored points: {e}")))?;
        Ok(ServerPointLog { finished, tx })
    }

    /// A claimed job's spec parsed, its datasets found and, for a sweep, its stored points read.
    async fn prepared(
        &self,
        job: &Claimed,
        point_tx: tokio::sync::mpsc::UnboundedSender<(usize, String)>,
    ) -> Prepared {
        // A big sweep's spec resolves tens of thousands of scenarios (a few hundred ms).
        let text = job.spec.clone();
        let parsed = self
            .prepare(move || {
                let value = serde_json::from_str::<Value>(&text)
                    .map_err(|e| SpecError::new("", format!("stored spec is not JSON: {e}")))?;
                Ok::<_, SpecError>((parse_job(&value)?, dataset_ids(&value)))
            })
            .await;
        let (spec, dataset_ids) = match parsed {
            Ok(Ok(parsed)) => parsed,
            Ok(Err(e)) => return Prepared::Invalid(e),
            Err(e) => {
                warn!(error = %e, "the spec parser panicked; leaving the job to its lease");
                return Prepared::LeftToLease;
            }
        };
        let sources = match self.server_sources(&dataset_ids).await {
            Ok(s) => s,
            Err(e) => {
                warn!(error = %e, "cannot look up the job's datasets; leaving it to its lease");
                return Prepared::LeftToLease;
            }
        };
        let point_log = match &spec {
            JobSpec::Sweep(sweep) => {
                match self.sweep_log(job, sweep.points.len(), point_tx).await {
                    Ok(log) => Some(log),
                    Err(e) => {
                        warn!(error = %e, "cannot read the sweep's stored points; leaving it to its lease");
                        return Prepared::LeftToLease;
                    }
                }
            }
            _ => None,
        };
        Prepared::Ready(Box::new((spec, sources, point_log)))
    }

    /// Awaits `work` renewing the job's lease meanwhile (its progress left as it is). None when
    /// the run lost the job meanwhile (its lease expired all the same and it was re-queued).
    ///
    /// The heartbeats are a future polled beside `work`, never awaited in a `select!` arm's
    /// body: `work` may hold the one writing connection (a sweep's `start_sweep`), and a
    /// heartbeat awaited while `work` was not polled waited for that connection until the
    /// pool's 30 s timeout. Every write stalled with it: submissions got a 500, and the job's
    /// own lease ran out (the crash test's stalls under load).
    async fn keeping_lease<T>(
        &self,
        job: &Claimed,
        work: impl std::future::Future<Output = T>,
    ) -> Option<T> {
        let lease_ms = self.config.lease.as_millis() as i64;
        let done = Notify::new();
        // True once `work` is done while the run still holds the job; false once it lost it.
        let beats = async {
            let mut tick = tokio::time::interval(self.config.progress_interval);
            // After a slow heartbeat the next is one interval on, not a burst of missed ones.
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            tick.tick().await;
            loop {
                tokio::select! {
                    biased; // once `work` is done, no further heartbeat
                    _ = done.notified() => return true,
                    _ = tick.tick() => {}
                }
                match self
                    .store
                    .heartbeat(&job.id, job.attempt, None, lease_ms)
                    .await
                {
                    Ok(None) => {
                        warn!("lost the job's lease while preparing it; stopping this run");
                        return false;
                    }
                    Ok(Some(_)) => {}
                    Err(e) => warn!(error = %e, "cannot renew the job's lease"),
                }
            }
        };
        tokio::pin!(work, beats);
        tokio::select! {
            out = &mut work => {
                // A heartbeat under way is let finish (not dropped mid-statement).
                done.notify_one();
                beats.await.then_some(out)
            }
            held = &mut beats => {
                debug_assert!(!held, "the beats end early only on a lost lease");
                None
            }
        }
    }

    /// Runs `f`, a claimed job's CPU-heavy work before its model runs (parsing a big spec,
    /// reading stored points), on the preparation thread: below the API's priority (at normal
    /// priority a 20,000-point sweep's few hundred ms of parsing took a core from the API),
    /// and not on the model pool, where it would wait behind running models while the job's
    /// lease, not yet heartbeated, ran out. `Err` when `f` panicked.
    async fn prepare<T: Send + 'static>(
        &self,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, String> {
        let (tx, rx) = oneshot::channel();
        self.prepare.spawn(move || {
            let _ = tx.send(std::panic::catch_unwind(AssertUnwindSafe(f)));
        });
        match rx.await {
            Ok(Ok(t)) => Ok(t),
            Ok(Err(_)) => Err("panicked".into()),
            Err(_) => Err("the preparation thread dropped the task".into()),
        }
    }

    /// Stores and clears `points`, retrying a busy database a few times (on failure they
    /// stay for the next heartbeat). `false` once this run lost the job.
    async fn store_points(&self, job: &Claimed, points: &mut Vec<(usize, String)>) -> bool {
        if points.is_empty() {
            return true;
        }
        for delay_ms in [50, 200, 1000] {
            match self.store.record_points(&job.id, job.attempt, points).await {
                Ok(true) => {
                    points.clear();
                    return true;
                }
                Ok(false) => return false,
                Err(e) => {
                    warn!(error = %e, "cannot store finished sweep points; retrying");
                    tokio::time::sleep(Duration::from_millis(delay_ms)).await;
                }
            }
        }
        true
    }

    async fn server_sources(&self, ids: &[String]) -> sqlx::Result<ServerSources> {
        let paths = self.store.dataset_paths(ids).await?;
        Ok(ServerSources {
            datasets: paths
                .into_iter()
                .map(|(id, p)| (id, PathBuf::from(p)))
                .collect(),
        })
    }
}

/// The dataset ids a spec names.
fn dataset_ids(spec: &Value) -> Vec<String> {
    sources_in(spec)
        .into_iter()
        .filter_map(|(_, s)| match s {
            Source::Dataset(id) => Some(id),
            Source::File(_) => None,
        })
        .collect()
}

/// Niceness of the model threads: when the API and the models want the same cores, the
/// scheduler serves requests first (a request needs microseconds, a job minutes), so
/// submissions stay fast while every core computes.
const WORKER_NICE: i32 = 10;

/// Lowers the calling thread's scheduling priority. On Linux the nice value belongs to the
/// thread, so this leaves the tokio threads as they are; elsewhere it does nothing.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: plain system calls on the calling thread's own id; no memory is shared.
        let failed = unsafe {
            let tid = libc::gettid() as libc::id_t;
            libc::setpriority(libc::PRIO_PROCESS, tid, WORKER_NICE) != 0
        };
        if failed {
            warn!("cannot lower the worker thread's priority; requests may wait for models");
        }
    }
}

fn failed(e: &JobError) -> Outcome {
    match e {
        JobError::Invalid(s) => Outcome::Failed {
            code: "invalid_spec".into(),
            message: s.message.clone(),
            field: Some(s.field.clone()).filter(|f| !f.is_empty()),
        },
        other => Outcome::Failed {
            code: "job_failed".into(),
            message: other.to_string(),
            field: None,
        },
    }
}

/// The calibration fit simulates at most this many times.
const CALIBRATE_RUNS: u64 = 24;

/// Runs of the whole record an audit simulates besides its nulls: 4 x 32 KL runs, the
/// calibrations (2 per seed, several models) and the probes; an estimate, for the frame limit.
const AUDIT_EXTRA_RUNS: u64 = 160;

/// The frames a job simulates when its record's length comes from a dataset: an audit (of a
/// flow series, or of frames it tracks) or a calibration to measured flows. None for other jobs.
fn dataset_cost_frames(spec: &JobSpec, row: &crate::store::datasets::DatasetRow) -> Option<u64> {
    let runs = match spec {
        JobSpec::Audit(audit) => audit.options.null_simulations as u64 + AUDIT_EXTRA_RUNS,
        JobSpec::Calibrate(_) => CALIBRATE_RUNS,
        _ => return None,
    };
    Some(DatasetSize::of(row)?.frames?.saturating_mul(runs))
}

/// A dataset's size from its stored details: a CSV's rows (flow pairs), or a frame file's
/// frames and frame size (an .npy's `shape` [frames, height, width], a Photron header's fields).
struct DatasetSize {
    /// The record's frames: a CSV's pairs + 1.
    frames: Option<u64>,
    pairs: Option<u64>,
    height_px: Option<u64>,
    width_px: Option<u64>,
    /// A flow CSV that may have a `speed_kmh` column: it has one, or it was stored before
    /// datasets said (then its geometry is left to the run, as with a speed column).
    has_speed: bool,
}

impl DatasetSize {
    fn of(row: &crate::store::datasets::DatasetRow) -> Option<Self> {
        let details = serde_json::from_str::<Value>(&row.details).ok()?;
        let get = |k: &str| details.get(k).and_then(Value::as_u64);
        let shape = |i: usize| {
            details
                .get("shape")
                .and_then(|s| s.get(i))
                .and_then(Value::as_u64)
        };
        let rows = get("rows");
        let frames = rows
            .map(|r| r + 1)
            .or_else(|| shape(0).or_else(|| get("frames")));
        Some(Self {
            frames,
            pairs: rows.or_else(|| frames.map(|f| f.saturating_sub(1))),
            height_px: shape(1).or_else(|| get("height_px")),
            width_px: shape(2).or_else(|| get("width_px")),
            has_speed: details.get("speed_kmh").and_then(Value::as_bool) != Some(false),
        })
    }
}

/// Whether the dataset at `field` is read as frames (`frames`, `measured.frames`).
fn reads_frames(field: &str) -> bool {
    field == "frames" || field.ends_with(".frames")
}

/// A dataset named where the job reads frames must hold frames, and a CSV must hold what the
/// job reads there: a peak curve for an illumination audit, flows elsewhere.
fn check_dataset_kind(
    spec: &JobSpec,
    field: &str,
    row: &crate::store::datasets::DatasetRow,
) -> Result<(), SpecError> {
    let wants_frames = reads_frames(field);
    let holds = match row.format.as_str() {
        "csv" => serde_json::from_str::<Value>(&row.details)
            .ok()
            .and_then(|d| d.get("content").and_then(Value::as_str).map(str::to_owned))
            .unwrap_or_default(),
        _ => "frames".to_owned(),
    };
    let wants = if wants_frames {
        "frames"
    } else if matches!(spec, JobSpec::IlluminationAudit(_)) {
        "peaks"
    } else {
        "flows"
    };
    if holds == wants {
        return Ok(());
    }
    let describe = |c: &str| match c {
        "frames" => "frames (.npy or a Photron pair)",
        "peaks" => "a peak curve (distance_m,peak)",
        "flows" => "a flow series (frame,du,dv)",
        _ => "data of another kind",
    };
    Err(SpecError::new(
        field,
        format!(
            "dataset '{}' ({}) holds {}; here the job reads {}",
            row.id,
            row.filename,
            describe(&holds),
            describe(wants)
        ),
    ))
}

/// What the job will refuse at run time for the dataset's size, refused at submit (the server
/// knows each dataset's rows or shape): an audit's record shorter than its statistics need,
/// frames too few to track, a roi outside the frame.
fn check_dataset_size(
    spec: &JobSpec,
    field: &str,
    row: &crate::store::datasets::DatasetRow,
) -> Result<(), SpecError> {
    let Some(size) = DatasetSize::of(row) else {
        return Ok(());
    };
    let min_flows = crate::audit::flows::MIN_FLOWS as u64;
    let refuse = |message: String| {
        Err(SpecError::new(
            field,
            format!("dataset '{}' ({}) {message}", row.id, row.filename),
        ))
    };
    if let JobSpec::Audit(a) = spec {
        if let Some(n) = size.pairs.filter(|&n| n < min_flows) {
            return refuse(format!(
                "holds {n} flow pairs; an audit needs at least {min_flows} for its spectra and \
                 null distributions"
            ));
        }
        // A stored flow series' length is known: the record's geometry is checked over it now,
        // not after the 202.
        if let (crate::spec::AuditMeasured::Flows(_), Some(n)) = (&a.measured, size.pairs) {
            crate::jobs::audit::check_record(a, n as usize, size.has_speed).map_err(|e| match e
                .field
                .as_str()
            {
                "measured" => SpecError::new(
                    field,
                    format!("dataset '{}' ({}): {}", row.id, row.filename, e.message),
                ),
                _ => e,
            })?;
        }
    }
    let track = match spec {
        JobSpec::Track(t) => Some(t),
        JobSpec::Audit(a) => match &a.measured {
            crate::spec::AuditMeasured::Frames(t) => Some(t.as_ref()),
            crate::spec::AuditMeasured::Flows(_) => None,
        },
        _ => None,
    };
    if let (Some(t), true) = (track, reads_frames(field)) {
        if let Some(f) = size.frames.filter(|&f| f < 2) {
            return refuse(format!("holds {f} frame(s): tracking needs at least two"));
        }
        if let (Some(r), Some(h), Some(w)) = (t.roi, size.height_px, size.width_px) {
            let (x_end, y_end) = (
                r.x_px as u64 + r.width_px as u64,
                r.y_px as u64 + r.height_px as u64,
            );
            if x_end > w || y_end > h {
                let roi_field = format!("{}roi", field.strip_suffix("frames").unwrap_or(""));
                return Err(SpecError::new(
                    roi_field,
                    format!(
                        "reaches x {x_end}, y {y_end} px; dataset '{}' frames are {w} x {h} px",
                        row.id
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn unknown_dataset(field: &str, id: &str) -> SpecError {
    SpecError::new(
        field,
        format!("no dataset '{id}' on this server; upload one with POST /v1/datasets"),
    )
}

/// What preparing a claimed job came to.
enum Prepared {
    Ready(Box<(JobSpec, ServerSources, Option<ServerPointLog>)>),
    /// The stored spec does not parse: the job fails naming the field.
    Invalid(SpecError),
    /// The store or the parser failed: the job is left to its lease (and re-run).
    LeftToLease,
}

/// A sweep's points as the service keeps them: those of earlier runs, read before the run
/// starts, and new ones sent to the worker task, which stores them with its heartbeats.
struct ServerPointLog {
    finished: Vec<PointResult>,
    tx: tokio::sync::mpsc::UnboundedSender<(usize, String)>,
}

impl PointLog for ServerPointLog {
    fn finished(&self) -> Vec<PointResult> {
        self.finished.clone()
    }

    fn record(&self, point: &PointResult) {
        // Points hold only numbers and strings: serialisation cannot fail. A closed channel
        // means the run is over and its outcome dropped; the point is simply recomputed.
        let text = serde_json::to_string(point).expect("points serialise");
        let _ = self.tx.send((point.index, text));
    }
}

/// The service's data sources: datasets it stored itself; never a client-supplied path.
pub struct ServerSources {
    datasets: HashMap<String, PathBuf>,
}

impl DataSources for ServerSources {
    fn resolve(&self, source: &Source, field: &str) -> Result<PathBuf, JobError> {
        match source {
            Source::Dataset(id) => match self.datasets.get(id) {
                None => Err(unknown_dataset(field, id).into()),
                // Its row is there but its files are not (removed outside occsim): said
                // without the server's path.
                Some(path) if !path.exists() => Err(SpecError::new(
                    field,
                    format!(
                        "dataset '{id}' is listed but its files are gone from the server's data directory; upload the data again"
                    ),
                )
                .into()),
                Some(path) => Ok(path.clone()),
            },
            Source::File(_) => Err(SpecError::new(
                field,
                "the server never reads a client's file path; name a dataset",
            )
            .into()),
        }
    }
}

/// Every data source a spec names, with its field path: any object with a `file` key, and
/// objects of the form `{"dataset": "<id>"}`. Walks the raw JSON so kinds added later are
/// covered without knowing their fields.
pub fn sources_in(spec: &Value) -> Vec<(String, Source)> {
    fn walk(v: &Value, path: &str, out: &mut Vec<(String, Source)>) {
        match v {
            Value::Object(map) => {
                if let Some(file) = map.get("file") {
                    let text = file.as_str().unwrap_or_default();
                    out.push((path.to_string(), Source::File(PathBuf::from(text))));
                } else if let (1, Some(Value::String(id))) = (map.len(), map.get("dataset")) {
                    out.push((path.to_string(), Source::Dataset(id.clone())));
                }
                for (k, child) in map {
                    walk(child, &join(path, k), out);
                }
            }
            Value::Array(items) => {
                for (i, child) in items.iter().enumerate() {
                    walk(child, &format!("{path}[{i}]"), out);
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(spec, "", &mut out);
    out
}

/// Simulated frames a job would compute, and the field to name when that is too many. Kinds
/// without a frame count (or added later) cost 0 here: their own validation bounds them.
pub fn cost_frames(spec: &JobSpec) -> (&'static str, u64) {
    #[allow(unreachable_patterns)]
    match spec {
        JobSpec::Simulate(s) => ("scenario.frames", u64::from(s.scenario.frames)),
        JobSpec::Sweep(s) => (
            "axes",
            s.points.iter().map(|p| u64::from(p.scenario.frames)).sum(),
        ),
        // A calibration to measured flows runs at their length unless the spec fixes it: the
        // dataset's record is counted when it is resolved (`dataset_cost_frames`).
        JobSpec::Calibrate(s)
            if matches!(s.target, crate::spec::CalibrationTarget::Measured(_))
                && !s.frames_given =>
        {
            ("", 0)
        }
        JobSpec::Calibrate(s) => (
            "scenario.frames",
            u64::from(s.scenario.frames) * CALIBRATE_RUNS,
        ),
        JobSpec::Illumination(s) => ("distances_m", s.distances_m.len() as u64),
        _ => ("", 0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A flow CSV stored before datasets recorded a `speed_kmh` column may have one: its
    /// geometry waits for the run, which drives it at the measured speed, instead of being
    /// refused at the scenario's speed.
    #[test]
    fn a_stored_series_that_does_not_say_whether_it_has_a_speed_may_have_one() {
        let row = |details: serde_json::Value| crate::store::datasets::DatasetRow {
            id: "d".into(),
            format: "csv".into(),
            filename: "f.csv".into(),
            bytes: 0,
            path: String::new(),
            details: details.to_string(),
            created_at: 0,
        };
        let has_speed = |details| DatasetSize::of(&row(details)).unwrap().has_speed;
        assert!(!has_speed(
            json!({"content": "flows", "rows": 8000, "speed_kmh": false})
        ));
        assert!(has_speed(
            json!({"content": "flows", "rows": 8000, "speed_kmh": true})
        ));
        assert!(has_speed(json!({"content": "flows", "rows": 8000})));
    }

    /// The preparation thread held up for 2.5 leases (as a big sweep's spec holds it on a
    /// loaded machine): the job waiting behind it keeps its lease and runs once. It was re-queued
    /// before, and after three expiries failed as `attempts_exhausted`.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_preparation_longer_than_the_lease_keeps_the_job() {
        let dir = tempfile::tempdir().unwrap();
        let config = Arc::new(Config::from_args(test_args(dir.path()), None).unwrap());
        let store = Store::open(&config.db).await.unwrap();
        let queue = Queue::new(store, config).unwrap();
        queue
            .prepare
            .spawn(|| std::thread::sleep(Duration::from_millis(2500)));
        let (id, _) = queue.submit(json!({"kind": "illumination"})).await.unwrap();
        let (phase_tx, phase_rx) = watch::channel(Phase::Running);
        let workers = {
            let queue = queue.clone();
            tokio::spawn(async move { queue.run_workers(phase_rx).await })
        };
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        let job = loop {
            let job = queue.store.job(&id).await.unwrap().unwrap();
            if job.status != "queued" && job.status != "running" {
                break job;
            }
            assert!(std::time::Instant::now() < deadline, "{job:?}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        assert_eq!(
            (job.status.as_str(), job.attempts),
            ("succeeded", 1),
            "{job:?}"
        );
        phase_tx.send_replace(Phase::Draining);
        workers.await.unwrap();
    }

    /// A preparation that holds the writing connection across heartbeats (as a sweep's start
    /// does, for long on a loaded machine) ends as soon as it lets go: its heartbeats wait for
    /// the connection beside it. They were awaited with the preparation not polled, so neither
    /// moved until the pool's 30 s acquire timeout, and every submission waited as long.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_preparation_holding_the_writer_is_not_deadlocked_by_its_heartbeats() {
        let dir = tempfile::tempdir().unwrap();
        let config = Config::from_args(test_args(dir.path()), None).unwrap();
        let store = Store::open(&config.db).await.unwrap();
        let queue = Queue::new(store, Arc::new(config)).unwrap();
        let (id, _) = queue.submit(json!({"kind": "illumination"})).await.unwrap();
        let job = queue.store.claim(60_000).await.unwrap().unwrap();
        assert_eq!(job.id, id);
        let writer = queue.store.writer_for_tests().clone();
        let work = async move {
            let connection = writer.acquire().await.unwrap();
            // Five progress intervals: heartbeats fall due while the connection is held.
            tokio::time::sleep(Duration::from_millis(1000)).await;
            drop(connection);
            7
        };
        let out = tokio::time::timeout(Duration::from_secs(10), queue.keeping_lease(&job, work))
            .await
            .expect("the preparation and its heartbeats deadlocked on the writing connection");
        assert_eq!(out, Some(7));
        // The run still holds the job: it was heartbeated, not lost.
        assert!(queue
            .store
            .heartbeat(&id, job.attempt, None, 1000)
            .await
            .unwrap()
            .is_some());
    }

    fn test_args(dir: &std::path::Path) -> crate::config::ServeArgs {
        crate::config::ServeArgs {
            addr: "127.0.0.1:0".parse().unwrap(),
            db: dir.join("q.db"),
            data_dir: None,
            workers: Some(1),
            max_queued: 10,
            max_attempts: 3,
            lease_s: 1.0,
            shutdown_grace_s: 1.0,
            max_body_bytes: 64 * 1024,
            max_upload_bytes: 1 << 20,
            max_job_frames: 1_000_000,
        }
    }

    #[test]
    fn sources_are_found_with_their_paths() {
        let spec = json!({
            "kind": "simulate",
            "measured": {"dataset": "abc"},
            "x": [{"file": "/etc/passwd"}],
        });
        let found = sources_in(&spec);
        assert_eq!(
            found,
            vec![
                ("measured".to_string(), Source::Dataset("abc".into())),
                ("x[0]".to_string(), Source::File("/etc/passwd".into())),
            ]
        );
    }

    #[test]
    fn server_sources_refuse_paths_and_unknown_ids() {
        let dir = tempfile::tempdir().unwrap();
        let stored = dir.path().join("a.csv");
        std::fs::write(&stored, "frame,du,dv\n").unwrap();
        let s = ServerSources {
            datasets: HashMap::from([
                ("a".to_string(), stored.clone()),
                ("gone".to_string(), dir.path().join("gone.csv")),
            ]),
        };
        assert_eq!(
            s.resolve(&Source::Dataset("a".into()), "measured").unwrap(),
            stored
        );
        // A dataset whose files went missing is refused without the server's path.
        match s.resolve(&Source::Dataset("gone".into()), "measured") {
            Err(JobError::Invalid(e)) => {
                assert!(
                    e.message
                        .contains("files are gone from the server's data directory"),
                    "{e}"
                );
                assert!(!e.message.contains(&*dir.path().to_string_lossy()), "{e}");
            }
            other => panic!("want an invalid-spec error, got {other:?}"),
        }
        for source in [
            Source::Dataset("b".into()),
            Source::File("/etc/passwd".into()),
        ] {
            match s.resolve(&source, "measured") {
                Err(JobError::Invalid(e)) => assert_eq!(e.field, "measured"),
                other => panic!("want an invalid-spec error, got {other:?}"),
            }
        }
    }
}
