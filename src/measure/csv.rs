//! CSV readers for measured flow series (`frame,du,dv`, optional `t_s` and `speed_kmh`, the
//! vehicle's speed over each pair, which audits drive their simulations at) and peak-luminance
//! curves (`distance_m,peak`). Errors name the row (1-based, counting the header as row 1).

use std::io::BufRead;

use crate::physics::motion::Flows;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{source_name} row {row}: {message}")]
pub struct CsvError {
    pub source_name: String,
    pub row: usize,
    pub message: String,
}

/// Most rows one CSV may have.
pub const ROWS_MAX: usize = 10_000_000;

/// Largest flow a series may hold, px per frame: the largest image side a camera may have.
pub const FLOW_MAX_PX: f64 = crate::spec::scenario::limits::SIDE_PX_MAX as f64;

fn columns(header: &str, want: &[&str], optional: &[&str]) -> Result<Vec<Option<usize>>, String> {
    // One name more than the known ones is enough to find the unexpected or repeated one (and
    // a header of a million commas costs no more than a short one).
    let names: Vec<String> = header
        .split(',')
        .take(want.len() + optional.len() + 1)
        .map(|s| s.trim().trim_start_matches('\u{feff}').to_string())
        .collect();
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n) {
            return Err(format!("column '{n}' appears twice in the header"));
        }
        if !want.contains(&n.as_str()) && !optional.contains(&n.as_str()) {
            let optional = if optional.is_empty() {
                String::new()
            } else {
                format!(" (optional: {})", optional.join(", "))
            };
            return Err(format!(
                "unexpected column '{n}'; the header must be {}{optional}",
                want.join(",")
            ));
        }
    }
    let mut idx = Vec::new();
    for w in want.iter().chain(optional) {
        let pos = names.iter().position(|n| n == w);
        if pos.is_none() && want.contains(w) {
            return Err(format!(
                "missing column '{w}'; the header must be {}",
                want.join(",")
            ));
        }
        idx.push(pos);
    }
    Ok(idx)
}

fn parse_rows<R: BufRead>(
    reader: R,
    source_name: &str,
    want: &[&str],
    optional: &[&str],
    mut row_fn: impl FnMut(usize, &[Option<f64>]) -> Result<(), String>,
) -> Result<usize, CsvError> {
    let err = |row: usize, message: String| CsvError {
        source_name: source_name.to_string(),
        row,
        message,
    };
    let mut lines = reader.lines();
    let header = match lines.next() {
        Some(Ok(h)) => h,
        Some(Err(e)) => return Err(err(1, format!("unreadable: {e}"))),
        None => {
            return Err(err(
                1,
                format!("empty file; expected a header {}", want.join(",")),
            ))
        }
    };
    let idx = columns(&header, want, optional).map_err(|m| err(1, m))?;
    // Every header name is a known column, so the header has as many cells as columns found.
    let header_cells = idx.iter().flatten().count();
    let mut n = 0;
    for (i, line) in lines.enumerate() {
        let row = i + 2;
        let line = line.map_err(|e| err(row, format!("unreadable: {e}")))?;
        if line.trim().is_empty() {
            continue;
        }
        if n >= ROWS_MAX {
            return Err(err(row, format!("more than {ROWS_MAX} rows")));
        }
        let cells: Vec<&str> = line.split(',').take(header_cells).map(str::trim).collect();
        // A value past the header's columns is data the header does not name (a shifted or
        // merged row); empty cells there (a trailing comma) are harmless.
        if line
            .split(',')
            .skip(header_cells)
            .any(|c| !c.trim().is_empty())
        {
            return Err(err(
                row,
                format!(
                    "more values than the header's {header_cells} columns ({})",
                    header.trim().trim_start_matches('\u{feff}')
                ),
            ));
        }
        let mut vals = Vec::with_capacity(idx.len());
        for (w, pos) in want.iter().chain(optional).zip(&idx) {
            let Some(p) = *pos else {
                vals.push(None);
                continue;
            };
            let cell = cells.get(p).copied().unwrap_or("");
            if cell.is_empty() {
                return Err(err(row, format!("{w} is missing")));
            }
            let v: f64 = cell
                .parse()
                .map_err(|_| err(row, format!("{w} = '{cell}' is not a number")))?;
            if !v.is_finite() {
                return Err(err(row, format!("{w} = {cell} is not finite")));
            }
            vals.push(Some(v));
        }
        row_fn(row, &vals).map_err(|m| err(row, m))?;
        n += 1;
    }
    Ok(n)
}

/// Reads a flow series. Frames must count up by one from the first row (no gaps).
pub fn read_flows<R: BufRead>(reader: R, source_name: &str) -> Result<Flows, CsvError> {
    read_flow_series(reader, source_name).map(|m| m.flows)
}

/// A measured flow series, with the vehicle's speed over each frame pair when the CSV has a
/// `speed_kmh` column.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeasuredFlows {
    pub flows: Flows,
    pub speed_kmh: Option<Vec<f64>>,
    /// The record's mean time step from its `t_s` column (first to last row), s; None without
    /// the column or with one row.
    pub frame_interval_s: Option<f64>,
}

/// How far a record's `t_s` step may be from 1 / fps (a tenth of a per cent of jitter is a
/// camera's clock; a record at another frame rate is off by tens of per cent).
pub const FRAME_INTERVAL_TOLERANCE: f64 = 0.01;

impl MeasuredFlows {
    /// Refuses a record whose `t_s` says another frame rate than the scenario's `fps`: its
    /// flows are per frame of that other rate, and a model at `fps` would be judged on them.
    pub fn check_frame_rate(&self, fps: f64) -> Result<(), String> {
        match self.frame_interval_s {
            Some(dt) if (dt * fps - 1.0).abs() > FRAME_INTERVAL_TOLERANCE => Err(format!(
                "its t_s column steps {} s a frame ({} fps) but scenario.fps is {fps}: set \
                 scenario.fps to the record's rate",
                (dt * 1e7).round() / 1e7,
                (10.0 / dt).round() / 10.0
            )),
            _ => Ok(()),
        }
    }
}

/// Reads a flow series with its optional `speed_kmh` column (each in (0, 300] km/h).
pub fn read_flow_series<R: BufRead>(
    reader: R,
    source_name: &str,
) -> Result<MeasuredFlows, CsvError> {
    let mut flows = Flows::default();
    let mut speeds = Vec::new();
    let mut first_frame: Option<f64> = None;
    let mut first_t_s: Option<f64> = None;
    let mut last_t_s: Option<f64> = None;
    let n = parse_rows(
        reader,
        source_name,
        &["frame", "du", "dv"],
        &["t_s", "speed_kmh"],
        |_, v| {
            if let Some(kmh) = v[4] {
                crate::spec::scenario::limits::SPEED_KMH
                    .check("speed_kmh", kmh)
                    .map_err(|e| format!("speed_kmh {}", e.message))?;
                speeds.push(kmh);
            }
            let frame = v[0].expect("required");
            let expected = first_frame.map(|f| f + flows.du.len() as f64);
            if let Some(e) = expected {
                if frame != e {
                    return Err(format!("frame {frame} where {e} was expected: rows must be consecutive frame pairs"));
                }
            } else {
                first_frame = Some(frame);
            }
            if let Some(t_s) = v[3] {
                if let Some(before) = last_t_s.filter(|&b| t_s <= b) {
                    return Err(format!(
                        "t_s = {t_s} after {before}: times must increase row by row"
                    ));
                }
                first_t_s.get_or_insert(t_s);
                last_t_s = Some(t_s);
            }
            let (du, dv) = (v[1].expect("required"), v[2].expect("required"));
            // A light moving further than the largest image side in one frame left the image:
            // no tracker measured that (a unit or parsing slip upstream).
            for (name, flow) in [("du", du), ("dv", dv)] {
                if flow.abs() > FLOW_MAX_PX {
                    return Err(format!(
                        "{name} = {flow:e} px per frame is beyond any image occsim models \
                         ({FLOW_MAX_PX} px a side): a flow is the light's motion between frames"
                    ));
                }
            }
            flows.du.push(du);
            flows.dv.push(dv);
            Ok(())
        },
    )?;
    if n == 0 {
        return Err(CsvError {
            source_name: source_name.to_string(),
            row: 2,
            message: "no data rows".into(),
        });
    }
    let frame_interval_s = match (first_t_s, last_t_s) {
        (Some(first), Some(last)) if n > 1 => Some((last - first) / (n - 1) as f64),
        _ => None,
    };
    Ok(MeasuredFlows {
        speed_kmh: (!speeds.is_empty()).then_some(speeds),
        flows,
        frame_interval_s,
    })
}

/// One measured brightest-pixel value at a distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakSample {
    pub distance_m: f64,
    pub peak: f64,
}

/// Reads a peak-luminance curve; distances must be positive (repeats allowed).
pub fn read_peaks<R: BufRead>(reader: R, source_name: &str) -> Result<Vec<PeakSample>, CsvError> {
    let mut out = Vec::new();
    let n = parse_rows(reader, source_name, &["distance_m", "peak"], &[], |_, v| {
        let (d, p) = (v[0].expect("required"), v[1].expect("required"));
        if d <= 0.0 {
            return Err(format!("distance_m = {d} must be positive"));
        }
        if p < 0.0 {
            return Err(format!("peak = {p} must not be negative"));
        }
        if let Some(before) = out.last().map(|s: &PeakSample| s.distance_m) {
            if d < before {
                return Err(format!(
                    "distance_m = {d} after {before}: rows must be in increasing distance \
                     (repeats allowed)"
                ));
            }
        }
        out.push(PeakSample {
            distance_m: d,
            peak: p,
        });
        Ok(())
    })?;
    if n == 0 {
        return Err(CsvError {
            source_name: source_name.to_string(),
            row: 2,
            message: "no data rows".into(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_flows_and_names_bad_rows() {
        let ok = read_flows(
            "frame,du,dv,t_s\n0,0.1,-0.2,0\n1,0.0,0.3,0.001\n".as_bytes(),
            "f.csv",
        )
        .unwrap();
        assert_eq!(ok.du, vec![0.1, 0.0]);
        assert_eq!(ok.dv, vec![-0.2, 0.3]);
        let m = read_flow_series(
            "frame,du,dv,t_s,speed_kmh\n0,0.1,0.2,0,50.5\n1,0.0,0.3,0.001,50.7\n".as_bytes(),
            "f.csv",
        )
        .unwrap();
        assert_eq!(m.speed_kmh, Some(vec![50.5, 50.7]));
        assert_eq!(m.flows.dv, vec![0.2, 0.3]);
        let none = read_flow_series("frame,du,dv\n0,0.1,0.2\n".as_bytes(), "f.csv").unwrap();
        assert_eq!(none.speed_kmh, None);
        let e = read_flow_series(
            "frame,du,dv,speed_kmh\n0,0.1,0.2,50\n1,0.1,0.2,-3\n".as_bytes(),
            "f.csv",
        )
        .unwrap_err();
        assert_eq!(e.row, 3);
        assert!(
            e.message.starts_with("speed_kmh must be in (0, 300]"),
            "{e}"
        );
        let e = read_flow_series("frame,du,dv,speed_kmh\n0,0.1,0.2,\n".as_bytes(), "f.csv")
            .unwrap_err();
        assert!(e.message.contains("speed_kmh is missing"), "{e}");
        let e = read_flows("frame,du,dv\n0,0.1,0.2\n1,nan,0.1\n".as_bytes(), "f.csv").unwrap_err();
        assert_eq!(e.row, 3);
        assert!(e.to_string().contains("du"), "{e}");
        let e = read_flows("frame,du,dv\n0,0.1,0.2\n2,0.1,0.1\n".as_bytes(), "f.csv").unwrap_err();
        assert!(e.message.contains("consecutive"), "{e}");
        let e = read_flows("frame,du,dv,du\n0,1,2,3\n".as_bytes(), "f.csv").unwrap_err();
        assert!(e.to_string().contains("'du' appears twice"), "{e}");
        let e = read_flows("frame,dx,dv\n".as_bytes(), "f.csv").unwrap_err();
        assert_eq!(e.row, 1);
        assert!(read_flows("frame,du,dv\n0,1,\n".as_bytes(), "f.csv")
            .unwrap_err()
            .message
            .contains("dv is missing"));
        // A header of commas: the first name past the known ones is the unexpected one.
        let e = read_flows(
            format!("frame,du,dv{}\n", ",".repeat(100_000)).as_bytes(),
            "f.csv",
        )
        .unwrap_err();
        assert!(e.message.starts_with("unexpected column ''"), "{e}");
        // Empty cells past the last column (trailing commas) are harmless, however many; a
        // value there is refused with its row.
        let wide = format!("frame,du,dv\n0,0.1,0.2{}\n", ",".repeat(100_000));
        assert_eq!(read_flows(wide.as_bytes(), "f.csv").unwrap().du, vec![0.1]);
        let e = read_flows(
            "frame,du,dv\n0,0.1,0.2\n1,0.1,0.2,0.3\n".as_bytes(),
            "f.csv",
        )
        .unwrap_err();
        assert_eq!(e.row, 3);
        assert_eq!(
            e.message,
            "more values than the header's 3 columns (frame,du,dv)"
        );
    }

    /// A record's `t_s` gives its frame rate, which must be the scenario's.
    #[test]
    fn the_t_s_step_must_be_the_scenario_frame_interval() {
        let csv = |dt: f64| {
            let rows: String = (0..5)
                .map(|k| format!("{k},0.1,0.2,{}\n", 10.0 + k as f64 * dt))
                .collect();
            read_flow_series(format!("frame,du,dv,t_s\n{rows}").as_bytes(), "f.csv").unwrap()
        };
        assert!(csv(0.001).check_frame_rate(1000.0).is_ok());
        assert!(csv(0.001004).check_frame_rate(1000.0).is_ok());
        let e = csv(0.002).check_frame_rate(1000.0).unwrap_err();
        assert!(
            e.starts_with(
                "its t_s column steps 0.002 s a frame (500 fps) but scenario.fps is 1000"
            ),
            "{e}"
        );
        // Without t_s (or with one row) the rate is the scenario's word.
        let plain = read_flow_series("frame,du,dv\n0,0.1,0.2\n1,0,0\n".as_bytes(), "f.csv");
        assert_eq!(plain.unwrap().frame_interval_s, None);
        let one = read_flow_series("frame,du,dv,t_s\n0,0.1,0.2,3\n".as_bytes(), "f.csv");
        assert_eq!(one.unwrap().frame_interval_s, None);
    }

    #[test]
    fn reads_peaks_with_repeats() {
        let p = read_peaks(
            "distance_m,peak\n10,200\n10,198\n20,50\n".as_bytes(),
            "p.csv",
        )
        .unwrap();
        assert_eq!(p.len(), 3);
        assert!(read_peaks("distance_m,peak\n-1,2\n".as_bytes(), "p.csv").is_err());
        let e = read_peaks(
            "distance_m,peak\n10,200\n\n20,50\n15,90\n".as_bytes(),
            "p.csv",
        )
        .unwrap_err();
        assert_eq!(e.row, 5, "the blank line counts: {e}");
        assert!(e.message.contains("distance_m = 15 after 20"), "{e}");
    }

    /// Flows no tracker measured (beyond the largest image side per frame) and times that do
    /// not increase are refused with their row.
    #[test]
    fn refuses_flows_beyond_any_image_and_times_out_of_order() {
        let e =
            read_flows("frame,du,dv\n0,0.1,0.2\n1,1e308,0.1\n".as_bytes(), "f.csv").unwrap_err();
        assert_eq!(e.row, 3);
        assert!(
            e.message.starts_with("du = 1e308 px per frame is beyond"),
            "{e}"
        );
        let e = read_flows("frame,du,dv\n0,0.1,-20000\n".as_bytes(), "f.csv").unwrap_err();
        assert!(e.message.starts_with("dv = -2e4"), "{e}");
        assert!(read_flows("frame,du,dv\n0,16384,-16384\n".as_bytes(), "f.csv").is_ok());
        let e = read_flows(
            "frame,du,dv,t_s\n0,0,0,0.002\n1,0,0,0.001\n".as_bytes(),
            "f.csv",
        )
        .unwrap_err();
        assert_eq!(e.row, 3);
        assert!(e.message.contains("t_s = 0.001 after 0.002"), "{e}");
    }
}
