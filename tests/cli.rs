//! `occsim run` as a user meets it: exit codes, one-line errors naming the field, stdin.

use std::io::Write;
use std::process::{Command, Output, Stdio};

fn occsim_stdin(args: &[&str], stdin: impl AsRef<[u8]>) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_occsim"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_ref())
        .unwrap();
    child.wait_with_output().unwrap()
}

fn run_spec(spec: &str) -> (i32, String, String) {
    let out = occsim_stdin(&["run", "-"], spec);
    (
        out.status.code().unwrap(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

#[test]
fn every_example_runs() {
    let dir = format!("{}/examples", env!("CARGO_MANIFEST_DIR"));
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let out = Command::new(env!("CARGO_BIN_EXE_occsim"))
                .arg("run")
                .arg(&path)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            assert!(v["kind"].is_string(), "{}", path.display());
        }
    }
}

#[test]
fn simulate_prints_the_contract_fields() {
    let (code, out, _) = run_spec(
        r#"{"kind":"simulate","scenario":{"link":"i2v","speed_kmh":30,"frames":500,"seed":1},"method":"analytic"}"#,
    );
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    for path in [
        "/stats/du/mean_px",
        "/stats/du/variance_px2",
        "/stats/du/max_abs_px",
        "/stats/dv/variance_px2",
        "/p_exceed_1px",
        "/histogram/bin_px",
    ] {
        assert!(v.pointer(path).is_some_and(|x| x.is_number()), "{path}");
    }
    assert!(v.pointer("/histogram/joint/counts").is_some());
}

#[test]
fn bad_specs_exit_2_with_one_line_naming_the_field() {
    let cases = [
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v","speed_kmh":-5}}"#,
            "scenario.speed_kmh: must be in (0, 300], got -5",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v","frames":1}}"#,
            "scenario.frames: must be in [2,",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"x2y"}}"#,
            "scenario.link",
        ),
        (r#"{"kind":"simulate","scenario":{}}"#, "scenario.link"),
        // A missing file names its field and where a relative path was looked for.
        (
            r#"{"kind":"audit","scenario":{"link":"i2v"},"measured":{"file":"no/such_flows.csv"}}"#,
            "measured: no/such_flows.csv: no such file or directory (a relative path is read from the current directory, /",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"v2v","sped_kmh":3}}"#,
            "scenario.sped_kmh",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"v2v"},"extra":1}"#,
            "extra",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"v2v","camera":{"width_px":0}}}"#,
            "scenario.camera.width_px",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"v2v","fps":"fast"}}"#,
            "scenario.fps",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v","transmitter":{"spacing_m":1}}}"#,
            "scenario.transmitter.spacing_m",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v","vibration":{"camera":{"pitch":{"modes":[{"freq_hz":600,"amplitude_mrad":1}]}}}}}"#,
            "scenario.vibration.camera.pitch.modes[0].freq_hz",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v","vibration":{"camera":{"wobble":{}}}}}"#,
            "scenario.vibration.camera.wobble",
        ),
        // A frame rate too slow for the default vibration's modes names the frame rate.
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v","fps":1e-300}}"#,
            "scenario.fps: is 1e-300 Hz, too slow for the link's default vibration",
        ),
        // Vibration that carries the transmitter out of the image names the vibration.
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v","vibration":{"camera":{"pitch":{"modes":[{"freq_hz":100,"amplitude_mrad":10000}]}}}}}"#,
            "scenario.vibration: the transmitter leaves the image",
        ),
        // Motion of hundreds of px per frame that stays in the image: its dense joint histogram
        // would take gigabytes, so it is refused naming the vibration.
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v","vibration":{"camera":{"yaw":{"modes":[{"freq_hz":499,"amplitude_mrad":100}]},"pitch":{"modes":[{"freq_hz":499,"amplitude_mrad":50}]}}}}}"#,
            "scenario.vibration: the flows span",
        ),
        // A sweep point whose geometry fails names the axis that set it, and the point.
        (
            r#"{"kind":"sweep","base":{"link":"i2v","distance_m":20,"speed_kmh":60,"frames":1000},"axes":{"led_offset_m":[[0,0],[0.001,0],[1,0]]}}"#,
            "axes.led_offset_m[2]: the transmitter leaves the image at frame 790",
        ),
        // A swept value that fails when its point runs is named as at submit, with the point.
        (
            r#"{"kind":"sweep","base":{"link":"i2v","frames":1000},"axes":{"vibration":[{},{"camera":{"pitch":{"modes":[{"freq_hz":100,"amplitude_mrad":10000}]}}}]}}"#,
            "axes.vibration[1]: at point 1 (",
        ),
        // ... and a base field that fails at a swept value names the point.
        (
            r#"{"kind":"sweep","base":{"link":"i2v","led_offset_m":[3,0]},"axes":{"distance_m":[100,60]}}"#,
            "base.led_offset_m: at point 1 ({\"distance_m\":60}): the transmitter leaves the image at frame",
        ),
        // The fields an audit's frames take, without the track job's own kind and scenario.
        (
            r#"{"kind":"audit","scenario":{"link":"i2v"},"measured":{"frames":{"file":"f.npy"},"bogus":1}}"#,
            "measured.bogus: unknown field `bogus`, expected one of `frames`, `fps`, `roi`, `threshold`, `subpixel`, `blink`",
        ),
        // Frames an audit tracks run at the scenario's rate, stated once.
        (
            r#"{"kind":"audit","scenario":{"link":"i2v"},"measured":{"frames":{"file":"f.npy"},"fps":500}}"#,
            "measured.fps: is 500 but scenario.fps is 1000",
        ),
        (
            r#"{"kind":"design","question":"focal_length","target_distance_m":0.5,"focal_length_range_mm":[1000,5000]}"#,
            "target_distance_m: must exceed the shortest of focal_length_range_mm",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v","led_offset_m":[0, 5000]}}"#,
            "scenario.led_offset_m[1]",
        ),
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v"},"measured":{"dataset":"abc"}}"#,
            "measured",
        ),
        (
            r#"{"kind":"sweep","base":{"link":"i2v"},"axes":{"speed_kmh":[30,-1]}}"#,
            "axes.speed_kmh[1]: must be in (0, 300]",
        ),
        (
            r#"{"kind":"illumination","led":{"diameter_mm":5,"half_angle_deg":95}}"#,
            "led.half_angle_deg",
        ),
        (
            r#"{"kind":"illumination","led":{"half_angle_deg":1e-300}}"#,
            "led.half_angle_deg: must be in [0.001, 90), got 1e-300",
        ),
        (
            r#"{"kind":"calibrate","scenario":{"link":"v2v","frames":2},"target":{"du_variance_px2":0.1,"dv_variance_px2":0.1}}"#,
            "scenario.frames: calibrating to variances needs at least 11 frames",
        ),
        (
            r#"{"kind":"illumination","distances_m":[10,-2]}"#,
            "distances_m[1]",
        ),
        (
            r#"{"kind":"calibrate","scenario":{"link":"i2v"}}"#,
            "target",
        ),
        (
            r#"{"kind":"teleport"}"#,
            "kind: unknown job kind 'teleport'",
        ),
        (r#"{"scenario":{}}"#, "kind"),
        (
            r#"{"kind":"sweep","base":{"link":"i2v"},"axes":{"transmitter.type":["array","led"]}}"#,
            "axes.transmitter.type: a sweep runs the analytic model",
        ),
        // An axis that is no scenario field is named as the axis, its values as values.
        (
            r#"{"kind":"sweep","base":{"link":"i2v"},"axes":{"speed":[30]}}"#,
            "axes.speed: is not a scenario field: unknown field `speed`",
        ),
        (
            r#"{"kind":"sweep","base":{"link":"i2v"},"axes":{"vibration":[{},{"camera":{"wobble":{}}}]}}"#,
            "axes.vibration[1]: unknown field `wobble`",
        ),
        // A device never ends: refused before any reader waits on it.
        (
            r#"{"kind":"simulate","scenario":{"link":"i2v"},"measured":{"file":"/dev/zero"}}"#,
            "measured: /dev/zero: a device, not a file or a folder of frames",
        ),
        (r#"{"kind":"simulate","#, "invalid JSON at line 1"),
    ];
    for (spec, want) in cases {
        let (code, out, err) = run_spec(spec);
        assert_eq!(code, 2, "{spec}: exit {code}, stderr {err}");
        assert!(out.is_empty(), "{spec}: nothing on stdout");
        assert!(
            err.contains(want),
            "{spec}: stderr {err:?} should contain {want:?}"
        );
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{spec}: one line, got {err:?}"
        );
    }
}

/// A spec that cannot be read is not an invalid spec: exit 1 (CONVENTIONS.md), one line.
#[test]
fn an_unreadable_spec_file_exits_1() {
    for (path, want) in [
        (
            "no/such/spec.json",
            "cannot read the spec no/such/spec.json: No such file",
        ),
        (
            "/dev/zero",
            "cannot read the spec /dev/zero: a device, not a file",
        ),
    ] {
        let out = occsim_stdin(&["run", path], "");
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(out.status.code(), Some(1), "{path}: {err}");
        assert!(err.starts_with(want), "{path}: {err}");
        assert!(out.stdout.is_empty());
    }
    // Bytes that are not UTF-8 are an invalid spec (exit 2).
    let out = occsim_stdin(&["run", "-"], b"{\"kind\": \"\xff\"}");
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.starts_with("the spec is not UTF-8 text (invalid byte at offset 10)"),
        "{err}"
    );
}

#[test]
fn driving_into_the_transmitter_is_rejected_with_the_frame() {
    let (code, _, err) = run_spec(
        r#"{"kind":"simulate","scenario":{"link":"i2v","speed_kmh":100,"distance_m":60}}"#,
    );
    assert_eq!(code, 2);
    assert!(err.starts_with("scenario.distance_m: "), "{err}");
    assert!(err.contains("at frame 2124"), "{err}");
    assert!(err.contains("greater than 139.9"), "{err}");
    // Past the range's end, only what can change is suggested.
    let (code, _, err) = run_spec(
        r#"{"kind":"simulate","scenario":{"link":"i2v","speed_kmh":300,"frames":1000000}}"#,
    );
    assert_eq!(code, 2);
    assert!(
        err.contains("lower speed_kmh or frames (distance_m is at most 10000)"),
        "{err}"
    );
}

#[test]
fn a_transmitter_leaving_the_image_is_rejected() {
    let (code, _, err) =
        run_spec(r#"{"kind":"simulate","scenario":{"link":"i2v","led_offset_m":[6, 0]}}"#);
    assert_eq!(code, 2);
    assert!(
        err.starts_with("scenario.led_offset_m: the transmitter leaves the image at frame"),
        "{err}"
    );
}

#[test]
fn measured_flows_from_a_file_give_kl() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flows.csv");
    let mut csv = String::from("frame,du,dv\n");
    for k in 0..999 {
        csv += &format!(
            "{k},{},{}\n",
            0.01 * ((k % 7) as f64 - 3.0),
            0.02 * ((k % 5) as f64 - 2.0)
        );
    }
    std::fs::write(&path, csv).unwrap();
    let spec = format!(
        r#"{{"kind":"simulate","scenario":{{"link":"v2i","frames":1000}},"measured":{{"file":{:?}}}}}"#,
        path
    );
    let (code, out, err) = run_spec(&spec);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["kl"]["kl_nats"].as_f64().unwrap() > 0.0);
    assert!(v["kl"]["kl_paper"].as_f64().unwrap() > 0.0);
    assert_eq!(v["warnings"], serde_json::json!([]), "the lengths match");
    // A simulation of another length than the series is compared, with a warning.
    let (code, out, err) = run_spec(&spec.replace(r#""frames":1000"#, r#""frames":200"#));
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let warning = v["warnings"][0].as_str().unwrap_or_default();
    assert!(
        warning.contains("999 pairs and the simulation 199") && warning.contains("to 1000"),
        "{v}"
    );

    std::fs::write(&path, "frame,du,dv\n0,0.1,0.1\n1,oops,0.1\n").unwrap();
    let (code, _, err) = run_spec(&spec);
    assert_eq!(code, 2);
    assert!(
        err.starts_with("measured: ") && err.contains("row 3") && err.contains("du"),
        "{err}"
    );
}

/// `--csv` writes the result's table: an illumination job's rows, a merged sweep's points; a
/// kind without one, or a shard, is refused before the work.
#[test]
fn csv_files_hold_the_rows_of_the_result() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("rows.csv");
    let csv_arg = csv.to_str().unwrap();
    let spec =
        r#"{"kind":"illumination","distances_m":[5,15.5,20],"pixel_model":{"fill_factor":0.5}}"#;
    let out = occsim_stdin(&["run", "-", "--csv", csv_arg], spec);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "distance_m,projected_area_px,dc_gain_total,dc_gain_pixel,normalized_peak,magnification,extended_peak_mean,extended_peak_sd"
    );
    assert_eq!(lines.len(), 4);
    // The row equals the JSON's (numbers as JSON prints them).
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let first: Vec<String> = ["distance_m", "projected_area_px", "dc_gain_total"]
        .iter()
        .map(|k| json["rows"][0][k].to_string())
        .collect();
    assert!(
        lines[1].starts_with(&first.join(",")),
        "{} vs {first:?}",
        lines[1]
    );

    let sweep =
        r#"{"kind":"sweep","base":{"link":"i2v","frames":300},"axes":{"speed_kmh":[20,40,60]}}"#;
    let spec_file = dir.path().join("sweep.json");
    std::fs::write(&spec_file, sweep).unwrap();
    let mut shards = Vec::new();
    for i in 0..2 {
        let out = occsim_stdin(
            &[
                "run",
                spec_file.to_str().unwrap(),
                "--shard",
                &format!("{i}/2"),
            ],
            "",
        );
        assert_eq!(out.status.code(), Some(0));
        let path = dir.path().join(format!("shard{i}.json"));
        std::fs::write(&path, out.stdout).unwrap();
        shards.push(path.to_str().unwrap().to_string());
    }
    let merged_csv = dir.path().join("points.csv");
    let out = occsim_stdin(
        &[
            "merge",
            &shards[0],
            &shards[1],
            "--csv",
            merged_csv.to_str().unwrap(),
        ],
        "",
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&merged_csv).unwrap();
    assert!(text.starts_with("index,speed_kmh,pairs,"), "{text}");
    assert_eq!(text.lines().count(), 4);

    let out = occsim_stdin(
        &["run", "-", "--csv", csv_arg],
        r#"{"kind":"simulate","scenario":{"link":"i2v"}}"#,
    );
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.starts_with("--csv applies to sweep and illumination specs; this spec is a simulate"),
        "{err}"
    );
    let out = occsim_stdin(
        &[
            "run",
            spec_file.to_str().unwrap(),
            "--shard",
            "0/2",
            "--csv",
            csv_arg,
        ],
        "",
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8(out.stderr)
        .unwrap()
        .contains("give --csv to `occsim merge`"));
}
