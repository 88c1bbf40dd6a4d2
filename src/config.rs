//! Settings of `occsim serve`, from the command line (and `OCCSIM_TOKEN` from the environment).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args, Clone)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// SQLite database file (created and migrated on start).
    #[arg(long, default_value = "occsim.db")]
    pub db: PathBuf,
    /// Where uploaded datasets are stored [default: `datasets/` beside the database].
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Jobs computed at once (threads of the worker pool) [default: the number of cores].
    #[arg(long)]
    pub workers: Option<usize>,
    /// Most queued jobs; past it submissions get 429 with Retry-After.
    #[arg(long, default_value_t = 10_000)]
    pub max_queued: i64,
    /// Runs of one job before it fails (a run ends early when the server dies under it).
    #[arg(long, default_value_t = 3)]
    pub max_attempts: i64,
    /// Seconds a running job's lease lasts without a heartbeat before it is re-queued.
    #[arg(long, default_value_t = 15.0)]
    pub lease_s: f64,
    /// Seconds running jobs get to finish after SIGTERM before they are re-queued.
    #[arg(long, default_value_t = 30.0)]
    pub shutdown_grace_s: f64,
    /// Largest JSON request body, in bytes.
    #[arg(long, default_value_t = 1 << 20)]
    pub max_body_bytes: usize,
    /// Largest dataset upload, in bytes.
    #[arg(long, default_value_t = 512 << 20)]
    pub max_upload_bytes: usize,
    /// Most simulated frames one job may compute (frames x sweep points x fits).
    #[arg(long, default_value_t = 50_000_000)]
    pub max_job_frames: u64,
}

/// The resolved settings the service runs with.
#[derive(Clone)]
pub struct Config {
    pub addr: SocketAddr,
    pub db: PathBuf,
    pub data_dir: PathBuf,
    pub workers: usize,
    pub max_queued: i64,
    pub max_attempts: i64,
    pub lease: Duration,
    pub shutdown_grace: Duration,
    /// How often a running job's progress and lease are written (and cancel is looked for).
    pub progress_interval: Duration,
    pub max_body_bytes: usize,
    pub max_upload_bytes: usize,
    pub max_job_frames: u64,
    /// Bearer token mutating requests need; `None` leaves the API open.
    pub token: Option<String>,
}

impl Config {
    pub fn from_args(args: ServeArgs, token: Option<String>) -> anyhow::Result<Self> {
        anyhow::ensure!(args.max_queued >= 1, "--max-queued must be at least 1");
        anyhow::ensure!(args.max_attempts >= 1, "--max-attempts must be at least 1");
        anyhow::ensure!(
            args.lease_s.is_finite() && args.lease_s >= 1.0,
            "--lease-s must be at least 1"
        );
        anyhow::ensure!(
            args.shutdown_grace_s.is_finite() && args.shutdown_grace_s >= 0.0,
            "--shutdown-grace-s must be a non-negative number"
        );
        let workers = args.workers.unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        });
        anyhow::ensure!(workers >= 1, "--workers must be at least 1");
        let data_dir = args.data_dir.unwrap_or_else(|| {
            args.db
                .parent()
                .unwrap_or(std::path::Path::new("."))
                .join("datasets")
        });
        Ok(Self {
            addr: args.addr,
            db: args.db,
            data_dir,
            workers,
            max_queued: args.max_queued,
            max_attempts: args.max_attempts,
            lease: Duration::from_secs_f64(args.lease_s),
            shutdown_grace: Duration::from_secs_f64(args.shutdown_grace_s),
            progress_interval: Duration::from_millis(200),
            max_body_bytes: args.max_body_bytes,
            max_upload_bytes: args.max_upload_bytes,
            max_job_frames: args.max_job_frames,
            token: token.filter(|t| !t.is_empty()),
        })
    }
}

// By hand, so the token can never reach a log line through `{:?}`.
impl std::fmt::Debug for Config {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Config")
            .field("addr", &self.addr)
            .field("db", &self.db)
            .field("data_dir", &self.data_dir)
            .field("workers", &self.workers)
            .field("max_queued", &self.max_queued)
            .field("max_attempts", &self.max_attempts)
            .field("lease", &self.lease)
            .field("shutdown_grace", &self.shutdown_grace)
            .field("max_body_bytes", &self.max_body_bytes)
            .field("max_upload_bytes", &self.max_upload_bytes)
            .field("max_job_frames", &self.max_job_frames)
            .field("token", &self.token.as_ref().map(|_| "<set>"))
            .finish()
    }
}
