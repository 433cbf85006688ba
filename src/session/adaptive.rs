//! `adaptive.csv`: an adaptive sweep's rounds, why each point was chosen.
//!
//! One row per chosen point, in the order it is measured; each round opens
//! with `#` lines giving the fits it judged by (reduced χ², the parameter
//! furthest from the target), and the last says why the sweep stopped. The
//! file is derived: every run of the sweep goes through the rounds again from
//! the rows on disk and writes it anew, so a resumed session's file is the one
//! an uninterrupted run writes. `pandas.read_csv(path, comment="#")` reads it.

use std::fmt::Write as _;
use std::path::Path;

use super::SessionError;

use crate::sweep::adaptive::{Decision, REST_STEPS, Reason, Round};

/// The file name inside a session.
pub const FILE: &str = "adaptive.csv";

/// The column row.
pub const COLUMNS: &str = "round,order,orientation_deg,inc_deg,rcv_deg,reason,detail,score";

/// The file's opening lines.
pub fn header() -> String {
    format!("# format: gonio-adaptive\n# version: 1.0\n{COLUMNS}\n")
}

/// The lines of one round.
pub fn round(r: &Round) -> String {
    let mut s = String::new();
    if r.index == 0 {
        let _ = writeln!(s, "# round 0: coarse pass");
    } else {
        let _ = writeln!(
            s,
            "# round {}: {}",
            r.index,
            match (&r.decision, r.fits) {
                (Decision::Stop(_), true) => "the best model fits within the noise".to_string(),
                (Decision::Stop(_), false) => "no model fits within the noise".to_string(),
                (Decision::Measure(_), true) =>
                    "the best model fits within the noise: choosing by information".to_string(),
                (Decision::Measure(p), false)
                    if p.iter()
                        .any(|p| matches!(p.reason, Reason::Rest { unbudgeted: true, .. })) =>
                {
                    "no model fits within the noise, and no budget can stop the sweep before the grid's end: the rest of the grid in one pass".to_string()
                }
                (Decision::Measure(p), false) if p.iter().any(|p| matches!(p.reason, Reason::Rest { .. })) => format!(
                    "no model fits within the noise, and no open point is further than {REST_STEPS} grid steps from a row: the rest of the grid in one pass"
                ),
                (Decision::Measure(_), false) => {
                    "no model fits within the noise: filling the grid where the residuals are largest".to_string()
                }
            }
        );
    }
    for a in &r.assessed {
        let worst = a.worst().map_or("no free parameter".to_string(), |(n, u)| {
            format!("largest relative u {n} {:.3} %", 100.0 * u)
        });
        let _ = writeln!(s, "#   {}: {} rows, chi2/dof {:.3}, {worst}", a.model, a.n, a.chi2_red);
    }
    match &r.decision {
        Decision::Measure(picks) => {
            for (k, p) in picks.iter().enumerate() {
                let (reason, detail, score) = p.reason.describe();
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{reason},{detail},{}",
                    r.index,
                    k + 1,
                    p.point.orientation,
                    p.point.inc,
                    p.point.rcv,
                    ryu::Buffer::new().format(score)
                );
            }
        }
        Decision::Stop(why) => {
            let _ = writeln!(s, "# stopped: {why}");
        }
    }
    s
}

/// What `adaptive.csv` says of a sweep, read back.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Record {
    /// Rounds after the coarse pass that chose points.
    pub rounds: usize,
    /// Points chosen for each reason, in order of first appearance.
    pub by_reason: Vec<(String, usize)>,
    /// Why it stopped, if it has.
    pub stopped: Option<String>,
}

/// Reads `path`; a row that is not `round,order,…` with numbers where they belong is an error naming its line.
pub fn read(path: &Path) -> Result<Record, SessionError> {
    let text = super::read_text(path)?;
    let mut rec = Record::default();
    let mut rounds = std::collections::BTreeSet::new();
    for (i, line) in text.lines().enumerate() {
        if let Some(why) = line.strip_prefix("# stopped: ") {
            rec.stopped = Some(why.to_string());
        }
        if line.starts_with('#') || line == COLUMNS {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let bad = |reason: String| SessionError::Corrupt {
            path: path.to_path_buf(),
            line: i + 1,
            reason,
        };
        if f.len() != 8 {
            return Err(bad(format!("{} fields where {COLUMNS} has 8", f.len())));
        }
        let round: usize = f[0]
            .parse()
            .map_err(|_| bad(format!("round is {:?}, not a whole number", f[0])))?;
        for (k, name) in [(2, "orientation_deg"), (3, "inc_deg"), (4, "rcv_deg"), (7, "score")] {
            f[k].parse::<f64>()
                .map_err(|_| bad(format!("{name} is {:?}, not a number", f[k])))?;
        }
        if round > 0 {
            rounds.insert(round);
        }
        match rec.by_reason.iter_mut().find(|(r, _)| r == f[5]) {
            Some(c) => c.1 += 1,
            None => rec.by_reason.push((f[5].to_string(), 1)),
        }
    }
    rec.rounds = rounds.len();
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_reads_back_and_a_damaged_row_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(FILE);
        let text = format!(
            "{}# round 0: coarse pass\n0,1,0,0,80,coarse,,0.0\n0,2,0,0,60,coarse,,0.0\n# round 1: x\n1,1,0,30,12,information,silk-ward,0.5\n# round 2: x\n# stopped: the point budget is spent\n",
            header()
        );
        std::fs::write(&path, &text).unwrap();
        let r = read(&path).unwrap();
        assert_eq!(r.rounds, 1);
        assert_eq!(r.by_reason, [("coarse".to_string(), 2), ("information".to_string(), 1)]);
        assert_eq!(r.stopped.as_deref(), Some("the point budget is spent"));
        std::fs::write(&path, text.replace("0,2,0,0,60", "0,2,0,x,60")).unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains(":6:") && e.contains("inc_deg"), "{e}");
    }
}
