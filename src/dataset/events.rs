//! The samples of the points a sweep (live or replayed) emits.

use crate::fit::{Dataset, Row};
use crate::sweep::event::SweepEvent;

/// The row of a measured point event (None for any other event).
pub fn row_of(event: &SweepEvent) -> Option<Row> {
    let SweepEvent::Point { m, .. } = event else {
        return None;
    };
    let a = m.angles;
    let to_fr = |y: f64| y / 100.0 / std::f64::consts::PI;
    Some(Row {
        geometry: [a.theta_i, a.phi_i, a.theta_o, a.phi_o],
        fr: m.brdf_y,
        orientation: m.orientation,
        xyz: Some([to_fr(m.xyz.x), to_fr(m.xyz.y), to_fr(m.xyz.z)]),
    })
}

/// The samples of the points a sweep (live or replayed) emitted, as the fitter takes them.
pub fn dataset_from_events(events: &[SweepEvent], max_theta: f64) -> Dataset {
    Dataset::from_rows(events.iter().filter_map(row_of), max_theta)
}
