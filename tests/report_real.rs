//! Figures rendered from real audit results (not hand-made JSON), through the CLI.

use std::process::Command;

#[test]
fn a_real_flow_audit_yields_histogram_and_signature_figures() {
    let dir = std::env::temp_dir().join(format!("occsim_report_real_{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_occsim"))
        .args(["run", "examples/audit_comma2k19_5s.json", "--figures"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let result: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for name in ["histograms", "signature"] {
        let svg = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap();
        roxmltree::Document::parse(&svg).unwrap();
        let verdict = result["verdict"].as_str().unwrap();
        assert!(svg.contains(&format!("verdict: {verdict}")), "{name}");
    }
    let h = std::fs::read_to_string(dir.join("histograms.svg")).unwrap();
    assert!(h.contains("du (px/frame)") && h.contains("density (1/px)"));
}
