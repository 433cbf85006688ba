//! An adaptive session's rows weighted by their shares of the plan's grid
//! (`sweep::shares`), for `gonio fit` and the fits after a sweep or a replay,
//! so each estimates the fit of the grid the sweep chose its points from.

use std::path::Path;

use anyhow::Result;

use crate::fit::Dataset;
use crate::instrument::profile::Profile;
use crate::session::manifest::Manifest;
use crate::session::{MANIFEST, SessionError};
use crate::sweep::shares::grid_shares;

/// How an adaptive session's rows were weighted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weighed {
    /// Points of the plan's grid within the fit's θ limit.
    pub grid: usize,
    /// The least and the greatest weight (their mean is 1).
    pub range: (f64, f64),
}

impl Weighed {
    /// What it was, as `gonio fit` prints it and `fit/summary.toml` records it.
    pub fn describe(&self) -> String {
        format!(
            "each row by its share of the adaptive sweep's grid of {} points, {:.2}–{:.2} (mean 1)",
            self.grid, self.range.0, self.range.1
        )
    }
}

/// Weights `data`, the rows of the session whose manifest is `manifest`, by
/// their shares of its plan's grid when the session is adaptive (the plan
/// fitted to the rig its last run recorded, as the sweep fitted it); None,
/// every weight left at 1, when it is not.
pub fn weigh(data: &mut Dataset, manifest: &Manifest, dir: &Path, max_theta: f64) -> Result<Option<Weighed>> {
    if !manifest.config.adaptive.enabled || data.samples.is_empty() {
        return Ok(None);
    }
    let corrupt = |reason: String| SessionError::Corrupt {
        path: dir.join(MANIFEST),
        line: 1,
        reason,
    };
    let mut plan = manifest
        .config
        .plan()
        .map_err(|e| corrupt(format!("the sweep's plan: {e}")))?;
    if let Some(table) = manifest.runs.last().and_then(|r| r.profile.clone()) {
        let profile: Profile = table
            .try_into()
            .map_err(|e| corrupt(format!("the last run's instrument profile: {e}")))?;
        profile.fit_plan(&mut plan).map_err(|e| corrupt(e.to_string()))?;
    }
    let shares = grid_shares(&plan, &data.samples, max_theta);
    for (s, w) in data.samples.iter_mut().zip(&shares.weights) {
        s.weight = *w;
    }
    let range = shares
        .weights
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), w| (lo.min(*w), hi.max(*w)));
    Ok(Some(Weighed {
        grid: shares.grid_points,
        range,
    }))
}
