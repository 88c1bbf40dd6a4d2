//! The target: a 1,000-point analytic sweep on 2 cores in under 10 s.
//! `cargo bench --bench sweep` prints the wall time; docs/figures.md records it.

use std::time::Instant;

use occsim::jobs::{execute, JobContext, LocalFiles};
use occsim::progress::Progress;
use occsim::report::sweep_csv;
use occsim::spec::parse_job;
use serde_json::json;

fn main() {
    // 10 speeds x 100 seeds of the i2v default (5000 frames at 1000 fps each): 1,000 points.
    let speeds: Vec<f64> = (1..=10).map(|i| 4.0 * i as f64).collect();
    let seeds: Vec<u64> = (1..=100).collect();
    let spec = parse_job(&json!({"kind": "sweep", "base": {"link": "i2v"},
        "axes": {"speed_kmh": speeds, "seed": seeds}}))
    .expect("valid sweep");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a rayon pool");
    let progress = Progress::new();
    let ctx = JobContext {
        sources: &LocalFiles,
        progress: &progress,
    };
    let mut times_s = Vec::new();
    for _ in 0..3 {
        let start = Instant::now();
        let result = pool
            .install(|| execute(&spec, &ctx))
            .expect("the sweep runs");
        times_s.push(start.elapsed().as_secs_f64());
        let rows = sweep_csv(&result).lines().count() - 1;
        assert_eq!(rows, 1000, "one CSV row per point");
    }
    times_s.sort_by(f64::total_cmp);
    println!(
        "sweep of 1000 analytic points (5000 frames each) on 2 threads: best {:.2} s, median {:.2} s, worst {:.2} s (target < 10 s)",
        times_s[0], times_s[1], times_s[2]
    );
}
