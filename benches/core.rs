//! Speed of the physics core: `cargo bench --bench core`.
//! Targets (issue 2): an analytic simulate of 5000 frames under 5 ms; a 9-speed x 3-link sweep
//! under 1 s on 2 cores.

use criterion::{criterion_group, criterion_main, Criterion};
use occsim::jobs::{execute, JobContext, LocalFiles};
use occsim::progress::Progress;
use occsim::spec::parse_job_str;

fn run(spec: &occsim::spec::JobSpec) -> serde_json::Value {
    execute(
        spec,
        &JobContext {
            sources: &LocalFiles,
            progress: &Progress::new(),
        },
    )
    .unwrap()
}

fn benches(c: &mut Criterion) {
    let simulate =
        parse_job_str(r#"{"kind":"simulate","scenario":{"link":"i2v","frames":5000}}"#).unwrap();
    c.bench_function("simulate_analytic_5000_frames", |b| {
        b.iter(|| run(&simulate))
    });

    let sweep = parse_job_str(
        r#"{"kind":"sweep","base":{"link":"i2v","frames":5000,"distance_m":150},
            "axes":{"link":["i2v","v2i","v2v"],"speed_kmh":[20,30,40,50,60,70,80,90,100]}}"#,
    )
    .unwrap();
    let mut group = c.benchmark_group("sweep");
    group.sample_size(20);
    group.bench_function("sweep_9_speeds_x_3_links_5000_frames", |b| {
        b.iter(|| run(&sweep))
    });
    group.finish();
}

criterion_group!(core, benches);
criterion_main!(core);
