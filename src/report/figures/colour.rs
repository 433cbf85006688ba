//! Colour science of a session: spectral radiance factors at the geometries
//! that matter, goniocolorimetry (L*, C*, h against the aspecular angle, a*b*
//! paths), colour differences between orientations at matching geometry, and
//! each model's directional albedo.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Entry, Key, Plot, err, model_color, tick, titled, with_legend};
use crate::color::{Lab, delta_e00};
use crate::report::data::{FitRecord, Point, SessionData};

/// The colour of the `i`th of `n` incidences: viridis from dark violet to green,
/// stopping short of its yellow, which vanishes on white.
pub fn incidence_color(i: usize, n: usize) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (53.0, 183.0, 121.0),
        (144.0, 215.0, 67.0),
    ];
    let t = if n <= 1 { 0.0 } else { i as f64 / (n - 1) as f64 } * (STOPS.len() - 1) as f64;
    let k = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Colours of the key geometries of the spectra.
const GEOMETRY_COLORS: [RGBColor; 4] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(120, 120, 120),
];

/// The geometries whose spectra a reader looks at first, at incidence `inc` and
/// orientation `o`: the mirror direction, next to the source (retro), the
/// brightest view away from both (off-specular, when it is not the mirror), the
/// normal view. Each is the measured row nearest the wanted view.
pub fn key_geometries<'a>(data: &'a SessionData, o: f64, inc: f64) -> Vec<(String, &'a Point, usize)> {
    let rows: Vec<(usize, &Point)> = data
        .points
        .iter()
        .enumerate()
        .filter(|(i, p)| {
            p.orientation == o && p.inc.round() == inc && data.spectra.get(*i).is_some_and(|s| !s.is_empty())
        })
        .collect();
    let nearest = |v: f64| {
        rows.iter()
            .min_by(|a, b| (a.1.rcv - v).abs().total_cmp(&(b.1.rcv - v).abs()))
            .copied()
    };
    let mut out: Vec<(String, &Point, usize)> = Vec::new();
    let mut push = |name: &str, row: Option<(usize, &'a Point)>| {
        if let Some((i, p)) = row
            && !out.iter().any(|(_, q, _)| std::ptr::eq(*q, p))
        {
            out.push((format!("{name}: θv {:+.0}°", p.rcv), p, i));
        }
    };
    push("mirror", nearest(inc));
    push("retro (beside the source)", nearest(-inc - data.occlusion() - 1.0));
    let away = rows
        .iter()
        .filter(|(_, p)| (p.rcv - inc).abs() > 10.0 && (p.rcv + inc).abs() > data.occlusion() + 5.0 && p.fr.is_finite())
        .max_by(|a, b| a.1.fr.total_cmp(&b.1.fr))
        .copied();
    push("brightest off-specular", away);
    push("normal view", nearest(0.0));
    out
}

/// β(λ) at the key geometries of one incidence, a panel per orientation.
pub struct Spectra<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// The incidence shown, degrees.
    pub incidence: f64,
}

impl Plot for Spectra<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 460)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = titled(
            root,
            &format!(
                "θi {:.0}°: spectral radiance factor β(λ) at key geometries, a panel per orientation ({})",
                self.incidence + 0.0,
                self.data.word()
            ),
        )?;
        let names = [
            "mirror",
            "retro (beside the source)",
            "brightest off-specular",
            "normal view",
        ];
        let entries: Vec<Entry> = names
            .iter()
            .zip(GEOMETRY_COLORS)
            .map(|(n, c)| Entry::new(*n, Key::Line(c, 2, None)))
            .collect();
        let plot = with_legend(&root, &entries)?;
        let orientations = self.data.orientations();
        let wl = &self.data.wavelengths;
        let (lo, hi) = (
            wl.first().copied().unwrap_or(380.0),
            wl.last().copied().unwrap_or(780.0),
        );
        let sets: Vec<Vec<(String, &Point, usize)>> = orientations
            .iter()
            .map(|o| key_geometries(self.data, *o, self.incidence))
            .collect();
        let top = sets
            .iter()
            .flatten()
            .flat_map(|(_, _, i)| self.data.spectra[*i].iter().copied())
            .filter(|v| v.is_finite())
            .fold(0.0, f64::max)
            .max(1e-3)
            * 1.1;
        let cells = plot.split_evenly((1, orientations.len().max(1)));
        for ((o, set), area) in orientations.iter().zip(&sets).zip(&cells) {
            let mut chart = ChartBuilder::on(area)
                .caption(format!("ψ {o:.0}°"), ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(34)
                .y_label_area_size(50)
                .build_cartesian_2d(lo..hi, 0.0..top)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("wavelength (nm)")
                .x_label_formatter(&tick)
                .y_desc("β")
                .x_labels(5)
                .y_label_formatter(&tick)
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(err)?;
            for (label, _, i) in set {
                let k = names.iter().position(|n| label.starts_with(n)).unwrap_or(0);
                let series: Vec<(f64, f64)> = wl
                    .iter()
                    .zip(&self.data.spectra[*i])
                    .map(|(w, b)| (*w, *b))
                    .filter(|(_, b)| b.is_finite())
                    .collect();
                chart
                    .draw_series(LineSeries::new(series, GEOMETRY_COLORS[k].stroke_width(2)))
                    .map_err(err)?;
                // Where the geometry is, on the curve's right end.
                if let Some((w, b)) = wl.last().zip(self.data.spectra[*i].last()) {
                    let text = label.rsplit(": ").next().unwrap_or_default().to_string();
                    let style = ("sans-serif", 11).into_font().color(&GEOMETRY_COLORS[k]);
                    chart
                        .draw_series(std::iter::once(Text::new(text, (*w - 60.0, *b), style)))
                        .map_err(err)?;
                }
            }
        }
        Ok(())
    }
}

/// C*ab and hab of a CIELAB colour.
fn chroma_hue(l: &Lab) -> (f64, f64) {
    (l.a.hypot(l.b), l.b.atan2(l.a).to_degrees().rem_euclid(360.0))
}

/// The signed aspecular angle of an in-plane row, degrees: from the mirror
/// direction, positive towards the source (ASTM E2194's 15°, 45°, 110° …),
/// negative beyond the mirror towards grazing.
pub fn signed_aspecular(p: &Point) -> f64 {
    p.inc.round() - p.rcv
}

/// L*, C*, h against the aspecular angle and the a*b* path, per incidence, at one orientation.
pub struct Goniocolour<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// Orientation ψ, degrees.
    pub orientation: f64,
}

impl Plot for Goniocolour<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 760)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = titled(
            root,
            &format!(
                "ψ {:.0}°: goniocolorimetry ({}, CIELAB under the session's colorimetry)",
                self.orientation,
                self.data.word()
            ),
        )?;
        let incidences = self.data.incidences();
        let n = incidences.len();
        let entries: Vec<Entry> = incidences
            .iter()
            .enumerate()
            .map(|(k, i)| Entry::new(format!("θi {:.0}°", i + 0.0), Key::Line(incidence_color(k, n), 2, None)))
            .collect();
        let plot = with_legend(&root, &entries)?;
        let rows: Vec<Vec<&Point>> = incidences
            .iter()
            .map(|inc| {
                let mut v: Vec<&Point> = self
                    .data
                    .points
                    .iter()
                    .filter(|p| p.orientation == self.orientation && p.inc.round() == *inc && p.lab[0].is_finite())
                    .collect();
                v.sort_by(|a, b| signed_aspecular(a).total_cmp(&signed_aspecular(b)));
                v
            })
            .collect();
        let panels = plot.split_evenly((2, 2));
        type Quantity = fn(&Point) -> f64;
        let quantities: [(&str, Quantity); 3] = [
            ("L*", |p| p.lab[0]),
            ("C*ab", |p| {
                chroma_hue(&Lab {
                    l: p.lab[0],
                    a: p.lab[1],
                    b: p.lab[2],
                })
                .0
            }),
            ("hab (°)", |p| {
                chroma_hue(&Lab {
                    l: p.lab[0],
                    a: p.lab[1],
                    b: p.lab[2],
                })
                .1
            }),
        ];
        let asp = rows.iter().flatten().map(|p| signed_aspecular(p));
        let (amin, amax) = asp.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        let (amin, amax) = if amin < amax {
            (amin - 5.0, amax + 5.0)
        } else {
            (-90.0, 180.0)
        };
        for ((name, q), area) in quantities.iter().zip(&panels) {
            let values = rows.iter().flatten().map(|p| q(p)).filter(|v| v.is_finite());
            let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
            let (lo, hi) = if lo < hi {
                (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
            } else {
                (lo - 1.0, lo + 1.0)
            };
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{name} against the aspecular angle"), ("sans-serif", 15))
                .margin(8)
                .x_label_area_size(34)
                .y_label_area_size(50)
                .build_cartesian_2d(amin..amax, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("aspecular angle (°): + towards the source, − beyond the mirror")
                .x_label_formatter(&tick)
                .y_desc(*name)
                .y_label_formatter(&tick)
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(err)?;
            for (k, r) in rows.iter().enumerate() {
                let c = incidence_color(k, n);
                chart
                    .draw_series(
                        r.iter()
                            .map(|p| Circle::new((signed_aspecular(p), q(p)), 2, c.filled())),
                    )
                    .map_err(err)?;
            }
        }
        // a*b*: each incidence's path in the order of the viewing angle.
        let ab = rows
            .iter()
            .flatten()
            .flat_map(|p| [p.lab[1], p.lab[2]])
            .filter(|v| v.is_finite());
        let (lo, hi) = ab.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if lo < hi { (lo - 1.0, hi + 1.0) } else { (-1.0, 1.0) };
        let mut chart = ChartBuilder::on(&panels[3])
            .caption("a*b* paths, retro side to specular side", ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(34)
            .y_label_area_size(50)
            .build_cartesian_2d(lo.min(0.0)..hi.max(0.0), lo.min(0.0)..hi.max(0.0))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("a*")
            .y_desc("b*")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(err)?;
        for (k, r) in rows.iter().enumerate() {
            let c = incidence_color(k, n);
            let mut path: Vec<&Point> = r.clone();
            path.sort_by(|a, b| a.rcv.total_cmp(&b.rcv));
            chart
                .draw_series(LineSeries::new(
                    path.iter().map(|p| (p.lab[1], p.lab[2])),
                    c.stroke_width(1),
                ))
                .map_err(err)?;
        }
        Ok(())
    }
}

/// ΔE00 between each pair of orientations at the same incidence and viewing
/// angle (within 0.5°), against the viewing angle, a panel per incidence.
pub struct OrientationDifference<'a> {
    /// The session.
    pub data: &'a SessionData,
}

/// Colours of the orientation pairs.
const PAIR_COLORS: [RGBColor; 3] = [RGBColor(0, 114, 178), RGBColor(213, 94, 0), RGBColor(0, 158, 115)];

impl OrientationDifference<'_> {
    /// The pairs of orientations compared.
    pub fn pairs(&self) -> Vec<(f64, f64)> {
        let o = self.data.orientations();
        let mut v = Vec::new();
        for (i, a) in o.iter().enumerate() {
            for b in &o[i + 1..] {
                v.push((*a, *b));
            }
        }
        v
    }
}

impl Plot for OrientationDifference<'_> {
    fn size(&self) -> (u32, u32) {
        let rows = self.data.incidences().len().div_ceil(3).max(1);
        (1200, 40 + 280 * rows as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = titled(
            root,
            "ΔE00 between orientations at the same geometry (the anisotropy a viewer sees)",
        )?;
        let pairs = self.pairs();
        let entries: Vec<Entry> = pairs
            .iter()
            .enumerate()
            .map(|(k, (a, b))| {
                Entry::new(
                    format!("ψ {a:.0}° against ψ {b:.0}°"),
                    Key::Line(PAIR_COLORS[k % 3], 2, None),
                )
            })
            .collect();
        let plot = with_legend(&root, &entries)?;
        let lab = |p: &Point| Lab {
            l: p.lab[0],
            a: p.lab[1],
            b: p.lab[2],
        };
        let incidences = self.data.incidences();
        let series: Vec<Vec<Vec<(f64, f64)>>> = incidences
            .iter()
            .map(|inc| {
                pairs
                    .iter()
                    .map(|(a, b)| {
                        let at = |o: f64| -> Vec<&Point> {
                            self.data
                                .points
                                .iter()
                                .filter(|p| p.orientation == o && p.inc.round() == *inc && p.lab[0].is_finite())
                                .collect()
                        };
                        let (pa, pb) = (at(*a), at(*b));
                        let mut v: Vec<(f64, f64)> = pa
                            .iter()
                            .filter_map(|p| {
                                let q = pb.iter().find(|q| (q.rcv - p.rcv).abs() <= 0.5)?;
                                Some((p.rcv, delta_e00(lab(p), lab(q))))
                            })
                            .collect();
                        v.sort_by(|x, y| x.0.total_cmp(&y.0));
                        v
                    })
                    .collect()
            })
            .collect();
        let top = series
            .iter()
            .flatten()
            .flatten()
            .map(|p| p.1)
            .fold(0.0, f64::max)
            .max(0.5)
            * 1.1;
        let cells = plot.split_evenly((incidences.len().div_ceil(3).max(1), 3));
        for ((inc, per_pair), area) in incidences.iter().zip(&series).zip(&cells) {
            let mut chart = ChartBuilder::on(area)
                .caption(format!("θi {:.0}°", inc + 0.0), ("sans-serif", 15))
                .margin(6)
                .x_label_area_size(34)
                .y_label_area_size(46)
                .build_cartesian_2d(-90f64..90f64, 0.0..top)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("θv (°), − retro side")
                .y_desc("ΔE00")
                .x_labels(7)
                .y_label_formatter(&tick)
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(err)?;
            for (k, v) in per_pair.iter().enumerate() {
                let c = PAIR_COLORS[k % 3];
                // Broken where a view is missing in either orientation.
                let spans = super::spans(&v.iter().map(|p| p.0).collect::<Vec<_>>());
                for (a, b) in spans {
                    let run: Vec<(f64, f64)> = v.iter().copied().filter(|p| p.0 >= a && p.0 <= b).collect();
                    chart
                        .draw_series(LineSeries::new(run, c.stroke_width(2)))
                        .map_err(err)?;
                }
            }
        }
        Ok(())
    }
}

/// Each joint fit's directional albedo (hemispherical reflectance for light
/// from θi) against the incidence.
pub struct Albedo<'a> {
    /// The fits.
    pub fits: Vec<&'a FitRecord>,
}

impl Plot for Albedo<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let root = titled(root, "directional albedo of each joint fit against the incidence")?;
        let entries: Vec<Entry> = self
            .fits
            .iter()
            .filter(|f| !f.albedo.is_empty())
            .map(|f| Entry::new(f.model.name(), Key::Line(model_color(f.model.name()), 2, None)))
            .collect();
        let plot = with_legend(&root, &entries)?;
        let values = self
            .fits
            .iter()
            .flat_map(|f| f.albedo.iter().map(|a| a.1))
            .filter(|v| v.is_finite());
        let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if lo < hi {
            (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        } else {
            (0.0, 1.0)
        };
        let mut chart = ChartBuilder::on(&plot)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..90f64, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("incidence θi (°)")
            .y_desc("directional albedo ∫ f_r cos θo dω")
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err)?;
        for f in self.fits.iter().filter(|f| !f.albedo.is_empty()) {
            let c = model_color(f.model.name());
            chart
                .draw_series(LineSeries::new(f.albedo.iter().copied(), c.stroke_width(2)))
                .map_err(err)?;
            chart
                .draw_series(f.albedo.iter().map(|p| Circle::new(*p, 3, c.filled())))
                .map_err(err)?;
        }
        Ok(())
    }
}
