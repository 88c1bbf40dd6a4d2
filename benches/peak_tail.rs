//! How often a chance in-band spectral peak passes a z: records of the model itself, each read
//! against a null of other runs as the audit reads a record (`occsim::audit::blind::chance_peaks`).
//! A calibrated z passes 1.645, 2, 2.5, 3 and 3.5 about 5 %, 2.3 %, 0.62 %, 0.135 % and 0.023 %
//! of the time; the first version's reading (the peak z-scored as a normal against the null
//! runs' maxima) is printed beside it. `cargo bench --bench peak_tail -- [null sets, default 10]
//! [records per set, 300] [frames, 5000] [null runs, 24]`; the test
//! `a_chance_spectral_peak_reads_as_often_as_its_z_says` is its small version.

use occsim::audit::blind::chance_peaks;

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    let arg = |i: usize, default: u64| -> u64 {
        args.get(i)
            .map_or(default, |a| a.parse().expect("a whole number"))
    };
    let (sets, per_set, frames, runs) = (arg(0, 10), arg(1, 300), arg(2, 5000), arg(3, 24));
    assert!(
        sets >= 1 && per_set >= 1 && runs >= 4 && frames >= 1024,
        "at least 1 null set of 1 record, 4 null runs and 1024 frames"
    );
    let peaks = chance_peaks(frames as u32, sets, per_set, runs);
    let mut dof = peaks.dof.clone();
    dof.sort_by(f64::total_cmp);
    println!(
        "{sets} null sets of {runs} runs, {per_set} records each, {frames} frames: {} peaks of \
         {} band bins; degrees of freedom per bin {:.1}-{:.1} (median {:.1})",
        peaks.z.len(),
        peaks.bins,
        dof[0],
        dof[dof.len() - 1],
        dof[dof.len() / 2],
    );
    println!("| z past | 1.645 | 2 | 2.5 | 3 | 3.5 |\n| --- | --- | --- | --- | --- | --- |");
    println!("| a normal | 5.0 % | 2.28 % | 0.62 % | 0.135 % | 0.023 % |");
    for (name, z) in [
        ("this z", &peaks.z),
        ("the first version", &peaks.first_version_z),
    ] {
        let past = |t: f64| 100.0 * z.iter().filter(|&&v| v > t).count() as f64 / z.len() as f64;
        println!(
            "| {name} | {:.2} % | {:.2} % | {:.2} % | {:.3} % | {:.3} % |",
            past(1.645),
            past(2.0),
            past(2.5),
            past(3.0),
            past(3.5)
        );
    }
}
