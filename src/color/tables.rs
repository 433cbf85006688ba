//! The CIE tables of `data/cie/`, embedded and parsed once.

use std::sync::OnceLock;

use super::{Colorimetry, Illuminant, Observer};

const CMF_2: &str = include_str!("../../data/cie/cie1931_2deg_cmf.csv");
const CMF_10: &str = include_str!("../../data/cie/cie1964_10deg_cmf.csv");
const D65: &str = include_str!("../../data/cie/illuminant_d65.csv");
const A: &str = include_str!("../../data/cie/illuminant_a.csv");

/// Rows of a headed numeric CSV; the tables are fixed build inputs, checked by the tests.
fn parse(text: &str) -> Vec<Vec<f64>> {
    let mut r = csv::Reader::from_reader(text.as_bytes());
    r.records()
        .filter_map(Result::ok)
        .map(|rec| rec.iter().filter_map(|v| v.trim().parse().ok()).collect())
        .collect()
}

/// `[nm, S, x̄, ȳ, z̄]` rows at 1 nm for an illuminant/observer pair.
fn build(c: Colorimetry) -> Vec<[f64; 5]> {
    let cmf = parse(match c.observer {
        Observer::Deg2 => CMF_2,
        Observer::Deg10 => CMF_10,
    });
    let spd = parse(match c.illuminant {
        Illuminant::D65 => D65,
        Illuminant::A => A,
    });
    cmf.iter()
        .filter_map(|row| {
            let s = spd.iter().find(|s| s.first() == row.first())?;
            match (row.as_slice(), s.as_slice()) {
                ([nm, x, y, z], [_, p]) => Some([*nm, *p, *x, *y, *z]),
                _ => None,
            }
        })
        .collect()
}

/// The table for `c`.
pub fn get(c: Colorimetry) -> &'static [[f64; 5]] {
    static CELLS: [OnceLock<Vec<[f64; 5]>>; 4] = [const { OnceLock::new() }; 4];
    let i = match (c.illuminant, c.observer) {
        (Illuminant::D65, Observer::Deg10) => 0,
        (Illuminant::D65, Observer::Deg2) => 1,
        (Illuminant::A, Observer::Deg10) => 2,
        (Illuminant::A, Observer::Deg2) => 3,
    };
    CELLS[i].get_or_init(|| build(c))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_table_covers_360_to_830_nm_at_1_nm() {
        for illuminant in [Illuminant::D65, Illuminant::A] {
            for observer in [Observer::Deg2, Observer::Deg10] {
                let t = get(Colorimetry { illuminant, observer });
                assert_eq!(t.len(), 471);
                assert_eq!((t[0][0], t[470][0]), (360.0, 830.0));
            }
        }
    }
}
