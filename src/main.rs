//! The `occsim` command line: thin; the work is in the library.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use occsim::jobs::shard::{merge, parse_shard, run_shard, Shard, INDEX_ENV};
use occsim::jobs::{execute, JobContext, JobError, LocalFiles};
use occsim::progress::Progress;
use occsim::spec::{parse_job_str, JobSpec};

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
        /// Also write the job's figures as SVG files into this folder.
        #[arg(long, value_name = "DIR")]
        figures: Option<PathBuf>,
        /// Also write the result's table as CSV into this file (sweeps: a row per point;
        /// illumination: a row per distance).
        #[arg(long, value_name = "FILE")]
        csv: Option<PathBuf>,
        /// Compute only shard I (0-based) of N of a sweep; JOB_COMPLETION_INDEX, when set, gives I.
        #[arg(long, value_name = "I/N")]
        shard: Option<String>,
    },
    /// Merge the results of `run --shard` into the result of the unsharded sweep.
    Merge {
        /// The shard results (JSON files), in any order.
        #[arg(required = true)]
        results: Vec<PathBuf>,
        /// Also write the merged sweep's figures as SVG files into this folder.
        #[arg(long, value_name = "DIR")]
        figures: Option<PathBuf>,
        /// Also write the merged sweep's points as CSV into this file.
        #[arg(long, value_name = "FILE")]
        csv: Option<PathBuf>,
    },
    /// Serve the HTTP API and its worker pool (see docs/service.md).
    Serve(occsim::config::ServeArgs),
    /// Print the OpenAPI document the server serves at /openapi.json.
    Openapi,
}

/// The spec's bytes. A device (`/dev/zero`) is refused, as it may never end; a pipe is read.
fn read_spec(path: &str) -> Result<Vec<u8>, String> {
    let mut bytes = Vec::new();
    if path == "-" {
        std::io::stdin()
            .read_to_end(&mut bytes)
            .map_err(|e| format!("cannot read the spec from stdin: {e}"))?;
        return Ok(bytes);
    }
    if std::fs::metadata(path).is_ok_and(|m| occsim::jobs::is_device(&m.file_type())) {
        return Err(format!(
            "cannot read the spec {path}: a device, not a file (give a JSON file, or - for stdin)"
        ));
    }
    std::fs::read(path).map_err(|e| format!("cannot read the spec {path}: {e}"))
}

/// What a run writes besides its result JSON.
#[derive(Clone, Copy)]
struct Outputs<'a> {
    figures: Option<&'a Path>,
    csv: Option<&'a Path>,
}

impl Outputs<'_> {
    /// Writes the figures and the CSV asked for.
    fn write(
        &self,
        kind: &str,
        spec: &serde_json::Value,
        result: &serde_json::Value,
    ) -> Result<(), String> {
        if let Some(dir) = self.figures {
            write_figures(dir, kind, spec, result)?;
        }
        if let Some(path) = self.csv {
            let csv = occsim::report::result_csv(kind, result)
                .ok_or_else(|| format!("{kind} results have no CSV form"))?;
            std::fs::write(path, csv)
                .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            eprintln!("wrote {}", path.display());
        }
        Ok(())
    }
}

fn run(spec_path: &str, outputs: Outputs, shard: Option<&str>) -> ExitCode {
    // An unreadable spec file is not an invalid spec: exit 1, as for any other failure. Bytes
    // that are not UTF-8 are an invalid spec: exit 2.
    let bytes = match read_spec(spec_path) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(1);
        }
    };
    let text = match String::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            eprintln!(
                "the spec is not UTF-8 text (invalid byte at offset {}): write it as UTF-8 JSON",
                e.utf8_error().valid_up_to()
            );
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
    // Refused before the work, not after it.
    if outputs.csv.is_some() {
        let why = if shard.is_some() {
            Some(
                "a shard's CSV would hold part of the sweep: give --csv to `occsim merge`"
                    .to_string(),
            )
        } else if !occsim::report::CSV_KINDS.contains(&spec.kind()) {
            Some(format!(
                "--csv applies to sweep and illumination specs; this spec is {}",
                occsim::jobs::a_kind(spec.kind())
            ))
        } else {
            None
        };
        if let Some(why) = why {
            eprintln!("{why}");
            return ExitCode::from(2);
        }
    }
    let shard: Option<Shard> = match shard {
        None => None,
        Some(arg) => match parse_shard(arg, std::env::var(INDEX_ENV).ok().as_deref()) {
            Ok(s) if matches!(spec, JobSpec::Sweep(_)) => {
                // The environment's index wins (the I of a Kubernetes template is a
                // placeholder); say so where a person wrote another one.
                let written = arg.split_once('/').and_then(|(i, _)| i.trim().parse().ok());
                if written.is_some_and(|i: usize| i != s.index) {
                    eprintln!(
                        "note: computing shard {}/{} ({INDEX_ENV} = {} sets the index, not the \
                         I of --shard {arg})",
                        s.index, s.count, s.index
                    );
                }
                Some(s)
            }
            Ok(_) => {
                eprintln!(
                    "--shard applies to sweep specs only; this spec is {}",
                    occsim::jobs::a_kind(spec.kind())
                );
                return ExitCode::from(2);
            }
            Err(e) => {
                eprintln!("{e}");
                return ExitCode::from(2);
            }
        },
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
            let ctx = JobContext {
                sources: &LocalFiles,
                progress: &progress,
            };
            match (&spec, shard) {
                (JobSpec::Sweep(s), Some(shard)) => run_shard(s, shard, &ctx)
                    .map(|r| serde_json::to_value(r).expect("results serialise")),
                _ => execute(&spec, &ctx),
            }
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
            let spec_json = serde_json::from_str(&text).unwrap_or(serde_json::Value::Null);
            if let Err(e) = outputs.write(spec.kind(), &spec_json, &value) {
                eprintln!("occsim: {e}");
                return ExitCode::from(1);
            }
            print_stdout(&serde_json::to_string_pretty(&value).expect("JSON values serialise"))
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

/// Writes every figure the result has as DIR/{name}.svg, and DIR/report.html showing them.
fn write_figures(
    dir: &Path,
    kind: &str,
    spec: &serde_json::Value,
    result: &serde_json::Value,
) -> Result<(), String> {
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("cannot create the figures folder {}: {e}", dir.display()))?;
    let figures = occsim::report::figures(kind, result);
    for f in &figures {
        let path = dir.join(format!("{}.svg", f.name));
        std::fs::write(&path, &f.svg)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    let names: Vec<String> = figures.into_iter().map(|f| f.name).collect();
    // A page beside the figures, to look at them with the key numbers in any browser.
    let page = occsim::report::html_page(&occsim::report::JobPageInput {
        id: "local",
        kind,
        status: "succeeded",
        progress: 1.0,
        spec_json: spec,
        result_json: Some(result),
        error: None,
        figure_names: &names,
        figures_href: "",
        links: &[],
    });
    let path = dir.join("report.html");
    std::fs::write(&path, page).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    let listed = if names.is_empty() {
        // Say why, rather than an empty list.
        let why = if kind == "sweep" {
            "a sweep's figures plot against a numeric axis (speed_kmh when swept), and this one \
             sweeps none"
        } else {
            "the result holds nothing its figures draw"
        };
        format!("no figure: {why} (docs/figures.md lists each kind's)")
    } else {
        names.join(", ")
    };
    eprintln!(
        "wrote {} figure(s) and report.html to {}: {listed}",
        names.len(),
        dir.display(),
    );
    Ok(())
}

fn merge_files(paths: &[PathBuf], outputs: Outputs) -> ExitCode {
    let mut results = Vec::with_capacity(paths.len());
    for p in paths {
        let parsed = std::fs::read_to_string(p)
            .map_err(|e| format!("cannot read {}: {e}", p.display()))
            .and_then(|t| {
                serde_json::from_str::<serde_json::Value>(&t)
                    .map_err(|e| format!("{} is not JSON: {e}", p.display()))
            });
        match parsed {
            Ok(v) => results.push(v),
            Err(e) => {
                eprintln!("{e}");
                return ExitCode::from(2);
            }
        }
    }
    match merge(&results) {
        Ok(v) => {
            if let Err(e) = outputs.write("sweep", &serde_json::Value::Null, &v) {
                eprintln!("occsim: {e}");
                return ExitCode::from(1);
            }
            print_stdout(&serde_json::to_string_pretty(&v).expect("JSON values serialise"))
        }
        Err(e) => {
            eprintln!("occsim merge: {e}");
            ExitCode::from(2)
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
        Command::Run {
            spec,
            figures,
            csv,
            shard,
        } => run(
            &spec,
            Outputs {
                figures: figures.as_deref(),
                csv: csv.as_deref(),
            },
            shard.as_deref(),
        ),
        Command::Merge {
            results,
            figures,
            csv,
        } => merge_files(
            &results,
            Outputs {
                figures: figures.as_deref(),
                csv: csv.as_deref(),
            },
        ),
        Command::Serve(args) => serve(args),
        Command::Openapi => {
            let mut doc = occsim::http::openapi::document_json();
            // `print_stdout` ends the document with a newline of its own.
            if doc.ends_with('\n') {
                doc.pop();
            }
            print_stdout(&doc)
        }
    }
}

/// Writes `text` and a newline to stdout. A reader that closed the pipe early (`| head`) ends
/// the output quietly with success, as Unix tools do, instead of a panic; any other write error
/// fails with exit 1.
fn print_stdout(text: &str) -> ExitCode {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|_| out.flush()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("occsim: cannot write the result: {e}");
            ExitCode::from(1)
        }
    }
}
