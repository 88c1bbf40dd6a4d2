//! The `occsim` command line: thin; the work is in the library.

use std::io::Read;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use occsim::jobs::{execute, JobContext, JobError, LocalFiles};
use occsim::progress::Progress;
use occsim::spec::parse_job_str;

#[derive(Parser)]
#[command(
    name = "occsim",
    version,
    about = "Channel simulator for image-sensor visible light communication"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one job spec in-process and print its result JSON on stdout.
    Run {
        /// The job spec file, or - for standard input.
        spec: String,
    },
    /// Serve the HTTP API and its worker pool (see docs/service.md).
    Serve(occsim::config::ServeArgs),
    /// Print the OpenAPI document the server serves at /openapi.json.
    Openapi,
}

fn read_spec(path: &str) -> Result<String, String> {
    if path == "-" {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .map_err(|e| format!("cannot read the spec from stdin: {e}"))?;
        Ok(s)
    } else {
        std::fs::read_to_string(path).map_err(|e| format!("cannot read the spec {path}: {e}"))
    }
}

fn run(spec_path: &str) -> ExitCode {
    let text = match read_spec(spec_path) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let spec = match parse_job_str(&text) {
        Ok(s) => s,
        Err(e) => {
            if e.field.is_empty() {
                eprintln!("{}", e.message);
            } else {
                eprintln!("{e}");
            }
            return ExitCode::from(2);
        }
    };
    let progress = Progress::new();
    let bar = indicatif::ProgressBar::new(1000);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {percent}% {elapsed}")
            .expect("valid template"),
    );
    bar.set_prefix(spec.kind());
    let result = std::thread::scope(|scope| {
        let worker = scope.spawn(|| {
            execute(
                &spec,
                &JobContext {
                    sources: &LocalFiles,
                    progress: &progress,
                },
            )
        });
        while !worker.is_finished() {
            bar.set_position((progress.fraction() * 1000.0) as u64);
            std::thread::sleep(Duration::from_millis(100));
        }
        worker.join()
    });
    bar.finish_and_clear();
    match result {
        Ok(Ok(value)) => {
            println!(
                "{}",
                serde_json::to_string_pretty(&value).expect("JSON values serialise")
            );
            ExitCode::SUCCESS
        }
        Ok(Err(JobError::Invalid(e))) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
        Ok(Err(e)) => {
            eprintln!("occsim: {e}");
            ExitCode::from(1)
        }
        Err(_) => {
            eprintln!("occsim: the job panicked (a bug; please report the spec)");
            ExitCode::from(1)
        }
    }
}

fn serve(args: occsim::config::ServeArgs) -> ExitCode {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    if std::env::var("OCCSIM_LOG_FORMAT").as_deref() == Ok("json") {
        logs.json().init();
    } else {
        logs.with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
            .init();
    }
    let config = match occsim::config::Config::from_args(args, std::env::var("OCCSIM_TOKEN").ok()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("occsim: {e}");
            return ExitCode::from(2);
        }
    };
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("occsim: cannot start the async runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(occsim::service::run(config)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("occsim: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Run { spec } => run(&spec),
        Command::Serve(args) => serve(args),
        Command::Openapi => {
            print!("{}", occsim::http::openapi::document_json());
            ExitCode::SUCCESS
        }
    }
}
