//! `measurements.csv`, "gsp-csv v1": header metadata, then one row per measured geometry.
//!
//! Comma separated, `.` decimal sign, UTF-8, LF line endings, RFC 3339 UTC
//! times: a spreadsheet, pandas or colour-science reads it without options
//! (`pandas.read_csv(path, comment="#")`).

use std::fmt::Write as _;
use std::path::Path;

use super::{SessionError, check_version, io_err};
use crate::color::Colorimetry;
use crate::sweep::event::Measurement;

/// Format name in the header.
pub const FORMAT: &str = "gsp-csv";
/// Version written.
pub const VERSION: &str = "1.0";

/// The column names, in order.
pub fn columns() -> Vec<String> {
    let mut c: Vec<String> = [
        "seq",
        "timestamp_utc",
        "orientation_deg",
        "pos_inc_deg",
        "pos_rcv_deg",
        "pos_tilt_deg",
        "pos_rot_deg",
        "theta_i_deg",
        "phi_i_deg",
        "theta_o_deg",
        "phi_o_deg",
        "aspecular_deg",
        "phase_deg",
        "int_time_ms",
        "n_avg",
        "range",
        "det_temp_c",
        "dark_id",
        "white_id",
        "flags",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    c.extend((0..41).map(|i| format!("beta_{}nm", 380 + 10 * i)));
    c.extend(
        ["u_beta_rel", "X", "Y", "Z", "L", "a", "b", "brdf_Y_sr"]
            .iter()
            .map(|s| s.to_string()),
    );
    c
}

/// The `# key: value` header lines and the column row.
pub fn header(meta: &[(&str, String)]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# format: {FORMAT}");
    let _ = writeln!(s, "# version: {VERSION}");
    for (k, v) in meta {
        let _ = writeln!(s, "# {k}: {}", v.replace('\n', " "));
    }
    let _ = writeln!(s, "{}", columns().join(","));
    s
}

/// Writes the header into the (empty) `measurements.csv` of session `dir`.
pub fn write_header(dir: &Path, meta: &[(&str, String)]) -> Result<(), SessionError> {
    use std::io::Write;
    let path = dir.join(super::MEASUREMENTS);
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(&path)
        .map_err(io_err(&path))?;
    f.write_all(header(meta).as_bytes())
        .and_then(|()| f.sync_data())
        .map_err(io_err(&path))
}

/// One row, newline included.
pub fn row(m: &Measurement, timestamp: &str) -> String {
    let mut s = String::with_capacity(700);
    let a = &m.angles;
    let p = &m.pose;
    let flags: Vec<&str> = m.flags.iter().map(|f| f.word()).collect();
    let _ = write!(
        s,
        "{},{timestamp},{:.3},{:.3},{:.3},{:.3},{:.3},{:.4},{:.4},{:.4},{:.4},{:.3},{:.3},{},{},{},{:.2},{},{},{}",
        m.seq,
        m.orientation,
        p.inc,
        p.rcv,
        p.tilt,
        p.rot,
        a.theta_i,
        a.phi_i,
        a.theta_o,
        a.phi_o,
        m.aspecular,
        m.phase,
        m.int_ms,
        m.avg,
        m.range,
        m.temp_c,
        m.dark_id,
        m.white_id,
        flags.join(";")
    );
    for b in &m.beta {
        if b.is_finite() {
            let _ = write!(s, ",{b:.6}");
        } else {
            s.push_str(",NaN");
        }
    }
    let _ = writeln!(
        s,
        ",{:.5},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.6}",
        m.u_beta_rel, m.xyz.x, m.xyz.y, m.xyz.z, m.lab.l, m.lab.a, m.lab.b, m.brdf_y
    );
    s
}

/// What resuming needs of a row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowKey {
    /// Row number.
    pub seq: u64,
    /// Nominal orientation.
    pub orientation: f64,
    /// Read-back incidence.
    pub inc: f64,
    /// Read-back view.
    pub rcv: f64,
    /// Sample-frame θi, φi, θo, φo, degrees (NaN in a file without them).
    pub angles: [f64; 4],
    /// f_r from Y, sr⁻¹ (NaN when unmeasured or absent).
    pub fr: f64,
    /// Relative counting uncertainty of β (NaN when absent).
    pub u_rel: f64,
}

/// The `# key: value` header lines of a file.
pub type Meta = Vec<(String, String)>;

/// Reads the header metadata and the key columns of every row; a row that
/// cannot be read is an error naming its line.
pub fn read_keys(path: &Path) -> Result<(Meta, Vec<RowKey>), SessionError> {
    let text = read_text(path)?;
    parse_keys(path, &text)
}

fn read_text(path: &Path) -> Result<String, SessionError> {
    if !path.exists() {
        return Err(SessionError::Missing {
            path: path.to_path_buf(),
        });
    }
    super::read_text(path)
}

/// The `# key: value` lines at the head of a file's text.
pub fn header_meta(text: &str) -> Meta {
    text.lines()
        .take_while(|l| l.starts_with('#'))
        .filter_map(|l| l.trim_start_matches('#').trim().split_once(": "))
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

/// The colorimetry a header names (`colorimetry: D65/10°, CIE 15 summation at 10 nm`).
pub fn colorimetry(meta: &Meta) -> Option<Colorimetry> {
    let (_, v) = meta.iter().find(|(k, _)| k == "colorimetry")?;
    v.split(',').next()?.parse().ok()
}

/// [`read_keys`] on text already read from `path`.
pub fn parse_keys(path: &Path, text: &str) -> Result<(Meta, Vec<RowKey>), SessionError> {
    let meta = header_meta(text);
    let get = |k: &str| meta.iter().find(|(mk, _)| mk == k).map(|(_, v)| v.clone());
    if get("format").as_deref() != Some(FORMAT) {
        return Err(SessionError::Corrupt {
            path: path.to_path_buf(),
            line: 1,
            reason: format!("not a {FORMAT} file (no `# format: {FORMAT}` header)"),
        });
    }
    check_version(path, FORMAT, &get("version").unwrap_or_default(), 1)?;
    let mut r = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let headers = r.headers().map_err(|e| SessionError::Corrupt {
        path: path.to_path_buf(),
        line: meta.len() + 3,
        reason: e.to_string(),
    })?;
    let headers = headers.clone();
    let col = |name: &str| headers.iter().position(|h| h == name);
    let (Some(cs), Some(co), Some(ci), Some(cr)) = (
        col("seq"),
        col("orientation_deg"),
        col("pos_inc_deg"),
        col("pos_rcv_deg"),
    ) else {
        return Err(SessionError::Corrupt {
            path: path.to_path_buf(),
            line: meta.len() + 3,
            reason: "the header row lacks seq, orientation_deg, pos_inc_deg or pos_rcv_deg".into(),
        });
    };
    let width = headers.len();
    // Every cell was checked to be a number below; a column the file lacks reads as NaN.
    let optional = |rec: &csv::StringRecord, name: &str| {
        col(name)
            .and_then(|i| rec.get(i))
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    let mut rows = Vec::new();
    for rec in r.records() {
        let rec = rec.map_err(|e| SessionError::Corrupt {
            path: path.to_path_buf(),
            line: e.position().map_or(0, |p| p.line() as usize),
            reason: e.to_string(),
        })?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        let bad = |reason: String| SessionError::Corrupt {
            path: path.to_path_buf(),
            line,
            reason,
        };
        if rec.len() != width {
            return Err(bad(format!("{} fields where the header has {width}", rec.len())));
        }
        let num = |i: usize, name: &str| -> Result<f64, SessionError> {
            // NaN and ±inf parse as numbers, but no angle the sweep writes is one.
            rec[i]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(format!("{name} is {:?}, not a finite number", &rec[i])))
        };
        // Every other cell is a number (NaN marks an unmeasured value) but the
        // timestamp and the flags: a row damaged anywhere is named here, before a
        // resume appends to the file or a fit reads it.
        for (i, name) in headers.iter().enumerate() {
            match name {
                "timestamp_utc" => {
                    humantime::parse_rfc3339(&rec[i])
                        .map_err(|_| bad(format!("timestamp_utc is {:?}, not an RFC 3339 time", &rec[i])))?;
                }
                "flags" => {}
                _ => {
                    rec[i]
                        .parse::<f64>()
                        .map_err(|_| bad(format!("{name} is {:?}, not a number", &rec[i])))?;
                }
            }
        }
        rows.push(RowKey {
            seq: rec[cs]
                .parse()
                .map_err(|_| bad(format!("seq is {:?}, not a whole number", &rec[cs])))?,
            orientation: num(co, "orientation_deg")?,
            inc: num(ci, "pos_inc_deg")?,
            rcv: num(cr, "pos_rcv_deg")?,
            angles: ["theta_i_deg", "phi_i_deg", "theta_o_deg", "phi_o_deg"].map(|n| optional(&rec, n)),
            fr: optional(&rec, "brdf_Y_sr"),
            u_rel: optional(&rec, "u_beta_rel"),
        });
    }
    Ok((meta, rows))
}

/// What re-processing needs of a row.
#[derive(Debug, Clone, PartialEq)]
pub struct RowRefs {
    /// Row number (= the sample scan's id in `raw.csv`).
    pub seq: u64,
    /// The row's timestamp, as written.
    pub timestamp: String,
    /// Nominal orientation.
    pub orientation: f64,
    /// Dark used.
    pub dark_id: u64,
    /// White used.
    pub white_id: u64,
    /// Flags, as written.
    pub flags: Vec<crate::sweep::event::Flag>,
}

/// Reads the header lines (in order) and each row's references; errors name the line.
pub fn read_refs(path: &Path) -> Result<(Meta, Vec<RowRefs>), SessionError> {
    let text = read_text(path)?;
    let (meta, keys) = parse_keys(path, &text)?;
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.starts_with('#'));
    let header: Vec<&str> = lines.next().map(|(_, h)| h.split(',').collect()).unwrap_or_default();
    let col = |n: &str| header.iter().position(|h| *h == n);
    let cols = (col("timestamp_utc"), col("dark_id"), col("white_id"), col("flags"));
    let (Some(ct), Some(cd), Some(cw), Some(cf)) = cols else {
        return Err(SessionError::Corrupt {
            path: path.to_path_buf(),
            line: meta.len() + 1,
            reason: "the header row lacks timestamp_utc, dark_id, white_id or flags".into(),
        });
    };
    let mut rows = Vec::new();
    for ((i, line), key) in lines.zip(keys) {
        let f: Vec<&str> = line.split(',').collect();
        let bad = |reason: String| SessionError::Corrupt {
            path: path.to_path_buf(),
            line: i + 1,
            reason,
        };
        let id = |k: usize| {
            f[k].parse::<u64>()
                .map_err(|_| bad(format!("{} is {:?}, not a whole number", header[k], f[k])))
        };
        let flags = f[cf]
            .split(';')
            .filter(|w| !w.is_empty())
            .map(|w| crate::sweep::event::Flag::from_word(w).ok_or_else(|| bad(format!("unknown flag {w:?}"))))
            .collect::<Result<Vec<_>, _>>()?;
        rows.push(RowRefs {
            seq: key.seq,
            timestamp: f[ct].to_string(),
            orientation: key.orientation,
            dark_id: id(cd)?,
            white_id: id(cw)?,
            flags,
        });
    }
    Ok((meta, rows))
}
