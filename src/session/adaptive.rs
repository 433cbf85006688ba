//! `adaptive.csv`: an adaptive sweep's rounds, why each point was chosen.
//!
//! One row per chosen point, in the order it is measured; each round opens
//! with `#` lines giving the fits it judged by (reduced χ², the parameter
//! furthest from the target), and the last says why the sweep stopped. The
//! file is derived: every run of the sweep goes through the rounds again from
//! the rows on disk and writes it anew, so a resumed session's file is the one
//! an uninterrupted run writes. `pandas.read_csv(path, comment="#")` reads it.

use std::fmt::Write as _;

use crate::sweep::adaptive::{Decision, Round};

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
            if r.fits {
                "the best model fits within the noise: choosing by information"
            } else {
                "no model fits within the noise: filling the grid where the residuals are largest"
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
