//! The CLI of issue 6: `run --figures DIR`, `run --shard I/N` (with JOB_COMPLETION_INDEX) and
//! `merge`, with exit code 2 for bad shard specs and shard sets.

use std::path::Path;
use std::process::{Command, Output};

fn occsim(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_occsim"));
    cmd.args(args).env_remove("JOB_COMPLETION_INDEX");
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("occsim runs")
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const SWEEP: &str = r#"{"kind": "sweep", "base": {"link": "v2i", "frames": 200},
    "axes": {"speed_kmh": [20, 50, 80, 110, 140], "link": ["v2i", "v2v"]}}"#;

#[test]
fn shards_from_the_cli_merge_to_the_unsharded_output() {
    let dir = tempfile::tempdir().unwrap();
    let spec = write(dir.path(), "sweep.json", SWEEP);
    let whole = occsim(&["run", &spec], &[]);
    assert!(whole.status.success(), "{}", stderr(&whole));
    let mut files = Vec::new();
    for i in 0..3 {
        // The index comes from JOB_COMPLETION_INDEX, as in a Kubernetes Indexed Job.
        let out = occsim(
            &["run", &spec, "--shard", "0/3"],
            &[("JOB_COMPLETION_INDEX", &i.to_string())],
        );
        assert!(out.status.success(), "{}", stderr(&out));
        // Where the written I is not the index used, a note says so.
        assert_eq!(
            stderr(&out).contains("JOB_COMPLETION_INDEX = "),
            i != 0,
            "{}",
            stderr(&out)
        );
        files.push(write(
            dir.path(),
            &format!("shard-{i}.json"),
            &String::from_utf8(out.stdout).unwrap(),
        ));
    }
    let figs = dir.path().join("figs");
    let merged = occsim(
        &[
            "merge",
            &files[2],
            &files[0],
            &files[1],
            "--figures",
            figs.to_str().unwrap(),
        ],
        &[],
    );
    assert!(merged.status.success(), "{}", stderr(&merged));
    assert_eq!(
        merged.stdout, whole.stdout,
        "merged shards differ from one run"
    );
    for name in ["variance.svg", "exceedance.svg", "mean.svg", "report.html"] {
        assert!(figs.join(name).is_file(), "{name} not written");
    }
    // A missing shard, a bad shard flag, a shard of a non-sweep: exit 2 with a reason.
    let missing = occsim(&["merge", &files[0], &files[2]], &[]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(
        stderr(&missing).contains("missing shard(s) 1 of 3"),
        "{}",
        stderr(&missing)
    );
    let not_shard = occsim(&["merge", &spec], &[]);
    assert_eq!(not_shard.status.code(), Some(2));
    for bad in ["3/3", "1", "x/2", "0/0"] {
        let out = occsim(&["run", &spec, "--shard", bad], &[]);
        assert_eq!(
            out.status.code(),
            Some(2),
            "--shard {bad}: {}",
            stderr(&out)
        );
    }
    let env_bad = occsim(
        &["run", &spec, "--shard", "0/3"],
        &[("JOB_COMPLETION_INDEX", "7")],
    );
    assert_eq!(env_bad.status.code(), Some(2));
    assert!(stderr(&env_bad).contains("JOB_COMPLETION_INDEX"));
    let sim = write(
        dir.path(),
        "sim.json",
        r#"{"kind": "simulate", "scenario": {"link": "v2i", "frames": 100}}"#,
    );
    let out = occsim(&["run", &sim, "--shard", "0/2"], &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("sweep"));
}

#[test]
fn run_writes_figures_and_a_report_page() {
    let dir = tempfile::tempdir().unwrap();
    let spec = write(
        dir.path(),
        "sim.json",
        r#"{"kind": "simulate", "scenario": {"link": "i2v", "frames": 500}}"#,
    );
    let figs = dir.path().join("out");
    let out = occsim(&["run", &spec, "--figures", figs.to_str().unwrap()], &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let svg = std::fs::read_to_string(figs.join("joint_density.svg")).unwrap();
    roxmltree::Document::parse(&svg).expect("valid SVG");
    let html = std::fs::read_to_string(figs.join("report.html")).unwrap();
    assert!(html.contains("src=\"joint_density.svg\""));
    assert!(html.contains("variance (px²)"));
}
