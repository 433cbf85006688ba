//! BRDF views the field expects, drawn from a fit and marked with what was
//! measured: a hemispherical map of f_r per incidence (the model filled in, each
//! measured geometry a dot), a 3-D lobe per incidence, and a half/difference
//! image slice as BRDF Explorer shows it.

use plotters::coord::Shift;
use plotters::element::BitMapElement;
use plotters::prelude::*;

use super::{Entry, Key, MEASURED, Plot, err, incidence_color, model_color, titled, with_colour_bar};
use crate::report::data::{FitRecord, SessionData};
use crate::units::{Vec3, sample_directions};

/// The sequential colour of `t` in [0, 1] (viridis without its yellow end).
fn sequential(t: f64) -> RGBColor {
    incidence_color((t.clamp(0.0, 1.0) * 1000.0).round() as usize, 1001)
}

/// log10 f_r's range for the colour scale: the decade-rounded span of `values`, at most 3 decades.
fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| *v > 0.0 && v.is_finite())
        .map(f64::log10)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (-3.0, 0.0);
    }
    let hi = (hi * 4.0).ceil() / 4.0;
    (((lo * 4.0).floor() / 4.0).max(hi - 3.0), hi)
}

/// The legend column with the colour bar of `range` (log10 f_r), and the plot area left of it.
fn with_bar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    entries: &[Entry],
    range: (f64, f64),
) -> Result<DrawingArea<DB, Shift>, String> {
    let steps = 40;
    let bar: Vec<(String, RGBColor)> = (0..steps)
        .map(|i| {
            let t = 1.0 - f64::from(i) / f64::from(steps - 1);
            let label = if i % 19 == 0 || i == steps - 1 {
                format!("{:.2e}", 10f64.powf(range.0 + t * (range.1 - range.0)))
            } else {
                String::new()
            };
            (label, sequential(t))
        })
        .collect();
    with_colour_bar(root, entries, Some("f_r (1/sr), log scale"), &bar, 4)
}

/// log10 f_r on an n × n grid over the unit square (NaN where there is none),
/// evaluated once and read at any pixel size by bilinear interpolation.
pub struct Grid {
    n: usize,
    values: Vec<f64>,
}

impl Grid {
    /// `fit` at the directions `at(u, v)` gives for the cell centres (u, v) in [0, 1]²
    /// (None: no value there), all in one batched evaluation.
    pub fn new(fit: &FitRecord, n: usize, at: impl Fn(f64, f64) -> Option<(Vec3, Vec3)>) -> Grid {
        let cells: Vec<Option<(Vec3, Vec3)>> = (0..n * n)
            .map(|k| at(((k % n) as f64 + 0.5) / n as f64, ((k / n) as f64 + 0.5) / n as f64))
            .collect();
        let pairs: Vec<(Vec3, Vec3)> = cells.iter().flatten().copied().collect();
        let fr = crate::brdf::models::eval_pairs(fit.model, &fit.params, pairs);
        let mut next = fr.into_iter();
        let values = cells
            .iter()
            .map(|c| match c {
                Some(_) => next.next().filter(|f| *f > 0.0).map_or(f64::NEG_INFINITY, f64::log10),
                None => f64::NAN,
            })
            .collect();
        Grid { n, values }
    }

    /// The finite values.
    pub fn finite(&self) -> impl Iterator<Item = f64> + '_ {
        self.values.iter().copied().filter(|v| v.is_finite())
    }

    /// The value at (u, v) in [0, 1]²: bilinear between the cell centres, the
    /// nearest cell where a neighbour has none.
    pub fn at(&self, u: f64, v: f64) -> f64 {
        let n = self.n;
        let (x, y) = (
            (u * n as f64 - 0.5).clamp(0.0, (n - 1) as f64),
            (v * n as f64 - 0.5).clamp(0.0, (n - 1) as f64),
        );
        let (i, j) = (
            (x.floor() as usize).min(n.saturating_sub(2)),
            (y.floor() as usize).min(n.saturating_sub(2)),
        );
        let (fx, fy) = (x - i as f64, y - j as f64);
        let g = |a: usize, b: usize| self.values[(b.min(n - 1)) * n + a.min(n - 1)];
        let q = [g(i, j), g(i + 1, j), g(i, j + 1), g(i + 1, j + 1)];
        if q.iter().all(|v| v.is_finite()) {
            (q[0] * (1.0 - fx) + q[1] * fx) * (1.0 - fy) + (q[2] * (1.0 - fx) + q[3] * fx) * fy
        } else {
            g(x.round() as usize, y.round() as usize)
        }
    }
}

/// Draws a raster of `size` at `pos` (pixels of `area`), each pixel's colour from `f`, white where None.
fn raster<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    pos: (i32, i32),
    size: (u32, u32),
    f: impl Fn(u32, u32) -> Option<RGBColor>,
) -> Result<(), String> {
    let mut buf = Vec::with_capacity(3 * (size.0 * size.1) as usize);
    for y in 0..size.1 {
        for x in 0..size.0 {
            let c = f(x, y).unwrap_or(WHITE);
            buf.extend([c.0, c.1, c.2]);
        }
    }
    let image = BitMapElement::with_owned_buffer(pos, size, buf).ok_or("raster buffer of the wrong size")?;
    area.draw(&image).map_err(err)
}

/// The colour of log10 f_r `v` on the scale `range`; the unmeasured grey where there is none.
fn shade(v: f64, range: (f64, f64)) -> RGBColor {
    if v.is_nan() {
        return super::UNMEASURED;
    }
    sequential(if v.is_finite() {
        (v - range.0) / (range.1 - range.0)
    } else {
        0.0
    })
}

/// f_r of the fit over the hemisphere at one incidence, a disc per orientation
/// (θo as the radius, φo as the angle, the warp to the right), each measured
/// geometry of that incidence a dot, the source and mirror directions marked.
pub struct Hemisphere<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// The fit filled in.
    pub fit: &'a FitRecord,
    /// Incidence, degrees.
    pub incidence: f64,
    /// Each orientation's disc: log10 f_r with θo as the radius and φo the angle (u right, v down).
    discs: Vec<Grid>,
}

/// Cells across a hemispherical map's grid.
const DISC_CELLS: usize = 90;

impl<'a> Hemisphere<'a> {
    /// The map of `fit` at `incidence` over each orientation of `data`.
    pub fn new(data: &'a SessionData, fit: &'a FitRecord, incidence: f64) -> Self {
        let discs = data
            .orientations()
            .iter()
            .map(|o| {
                let (l, _) = sample_directions(incidence, 0.0, 0.0, *o);
                Grid::new(fit, DISC_CELLS, |u, v| {
                    let (x, y) = (2.0 * u - 1.0, 1.0 - 2.0 * v);
                    let r = x.hypot(y);
                    (r < 1.0).then(|| (l, Vec3::from_polar_deg(r * 90.0, y.atan2(x).to_degrees())))
                })
            })
            .collect();
        Hemisphere {
            data,
            fit,
            incidence,
            discs,
        }
    }
}

impl Plot for Hemisphere<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 440)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let f = self.fit;
        let root = titled(
            root,
            &format!(
                "θi {:.0}°: f_r over the hemisphere of views, the joint {} fit, and where the sweep measured",
                self.incidence + 0.0,
                f.model.name()
            ),
        )?;
        let orientations = self.data.orientations();
        // The colour scale spans what the fit takes over every disc.
        let range = log_range(self.discs.iter().flat_map(Grid::finite).map(|v| 10f64.powf(v)));
        let entries = [
            Entry::new(format!("{} geometry", self.data.word()), Key::Dot(MEASURED)),
            Entry::new("source direction", Key::Dot(super::polar::SOURCE)),
        ];
        let plot = with_bar(&root, &entries, range)?;
        let cells = plot.split_evenly((1, orientations.len().max(1)));
        let font = ("sans-serif", 15).into_font().color(&BLACK);
        for (o, area) in orientations.iter().zip(&cells) {
            let (w, h) = area.dim_in_pixel();
            let radius = (w.min(h.saturating_sub(40)) / 2).saturating_sub(8).max(10) as i32;
            let centre = (w as i32 / 2, 30 + radius);
            area.draw(&Text::new(format!("ψ {o:.0}°"), (centre.0 - 20, 4), font.clone()))
                .map_err(err)?;
            let (l, _) = sample_directions(self.incidence, 0.0, 0.0, *o);
            let side = (2 * radius) as u32;
            let disc = &self.discs[orientations.iter().position(|p| p == o).unwrap_or(0)];
            raster(area, (centre.0 - radius, centre.1 - radius), (side, side), |x, y| {
                let (u, v) = (
                    (f64::from(x) + 0.5) / f64::from(side),
                    (f64::from(y) + 0.5) / f64::from(side),
                );
                if (2.0 * u - 1.0).hypot(2.0 * v - 1.0) >= 1.0 {
                    return None;
                }
                Some(shade(disc.at(u, v), range))
            })?;
            let at = |theta: f64, phi: f64| {
                let r = theta / 90.0 * f64::from(radius);
                let (s, c) = phi.to_radians().sin_cos();
                (centre.0 + (r * c).round() as i32, centre.1 - (r * s).round() as i32)
            };
            area.draw(&Circle::new(centre, radius, BLACK.stroke_width(1)))
                .map_err(err)?;
            for p in self
                .data
                .points
                .iter()
                .filter(|p| p.orientation == *o && p.inc.round() == self.incidence)
            {
                area.draw(&Circle::new(at(p.geometry[2], p.geometry[3]), 2, MEASURED.filled()))
                    .map_err(err)?;
            }
            let (ti, pi) = l.to_polar_deg();
            area.draw(&Circle::new(at(ti, pi), 6, super::polar::SOURCE.filled()))
                .map_err(err)?;
            let small = ("sans-serif", 11).into_font().color(&BLACK);
            area.draw(&Text::new(
                "warp: left to right",
                (centre.0 + radius - 90, centre.1 + radius + 4),
                small,
            ))
            .map_err(err)?;
        }
        Ok(())
    }
}

/// f_r as a 3-D surface over the hemisphere at one incidence (the radius along
/// each view direction is f_r), a wireframe per orientation seen obliquely.
pub struct Lobe<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// The fit.
    pub fit: &'a FitRecord,
    /// Incidence, degrees.
    pub incidence: f64,
}

impl Plot for Lobe<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 440)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let f = self.fit;
        let root = titled(
            root,
            &format!(
                "θi {:.0}°: the joint {} fit's lobe in 3-D (radius f_r along each view up to the largest measured θo)",
                self.incidence + 0.0,
                f.model.name()
            ),
        )?;
        let c = model_color(f.model.name());
        let entries = [
            Entry::new(f.model.name(), Key::Line(c, 1, None)),
            Entry::new("source direction", Key::Line(super::polar::SOURCE, 3, None)),
            Entry::new("surface normal", Key::Line(MEASURED, 1, None)),
        ];
        let plot = super::with_legend(&root, &entries)?;
        let orientations = self.data.orientations();
        let cells = plot.split_evenly((1, orientations.len().max(1)));
        let font = ("sans-serif", 15).into_font().color(&BLACK);
        // An oblique camera: azimuth −60°, elevation 30°.
        let (sa, ca) = (-60f64).to_radians().sin_cos();
        let (se, ce) = 30f64.to_radians().sin_cos();
        let project = |p: Vec3| (p.x * ca - p.y * sa, (p.x * sa + p.y * ca) * se + p.z * ce);
        for (o, area) in orientations.iter().zip(&cells) {
            let (l, _) = sample_directions(self.incidence, 0.0, 0.0, *o);
            // Up to the largest measured angle: beyond it the model is unconstrained
            // and some models diverge at grazing.
            let top = self.data.max_theta();
            let lines: Vec<Vec<(f64, f64)>> = (0..24)
                .map(|k| {
                    (0..=30)
                        .map(|t| (f64::from(t) / 30.0 * top, f64::from(k) * 15.0))
                        .collect()
                })
                .chain((1..=8).map(|t| {
                    (0..=72)
                        .map(|k| (f64::from(t) / 8.0 * top, f64::from(k) * 5.0))
                        .collect()
                }))
                .collect();
            // Every vertex in one batched evaluation.
            let dirs: Vec<Vec3> = lines
                .iter()
                .flatten()
                .map(|(t, p)| Vec3::from_polar_deg(*t, *p))
                .collect();
            let fr = crate::brdf::models::eval_pairs(f.model, &f.params, dirs.iter().map(|d| (l, *d)));
            let mut vertex = dirs.iter().zip(fr).map(|(d, r)| {
                let r = r.max(0.0);
                project(Vec3::new(d.x * r, d.y * r, d.z * r))
            });
            let wire: Vec<Vec<(f64, f64)>> = lines
                .iter()
                .map(|line| vertex.by_ref().take(line.len()).collect())
                .collect();
            let (meridians, parallels) = wire.split_at(24);
            let all = meridians.iter().chain(parallels).flatten();
            let extent = all.fold(1e-9f64, |m, p| m.max(p.0.abs()).max(p.1.abs()));
            let (w, h) = area.dim_in_pixel();
            let scale = f64::from(w.min(h.saturating_sub(30))) / 2.0 / extent * 0.9;
            let centre = (f64::from(w) / 2.0, f64::from(h) * 0.62);
            let px = |p: (f64, f64)| {
                (
                    (centre.0 + p.0 * scale).round() as i32,
                    (centre.1 - p.1 * scale).round() as i32,
                )
            };
            area.draw(&Text::new(format!("ψ {o:.0}°"), (w as i32 / 2 - 20, 4), font.clone()))
                .map_err(err)?;
            for line in meridians.iter().chain(parallels) {
                area.draw(&PathElement::new(
                    line.iter().map(|p| px(*p)).collect::<Vec<_>>(),
                    c.stroke_width(1),
                ))
                .map_err(err)?;
            }
            let reach = extent * 0.9;
            let source = project(Vec3::new(l.x * reach, l.y * reach, l.z * reach));
            area.draw(&PathElement::new(
                vec![px((0.0, 0.0)), px(source)],
                super::polar::SOURCE.stroke_width(3),
            ))
            .map_err(err)?;
            area.draw(&PathElement::new(
                vec![px((0.0, 0.0)), px(project(Vec3::new(0.0, 0.0, reach)))],
                MEASURED,
            ))
            .map_err(err)?;
        }
        Ok(())
    }
}

/// A half/difference image slice, as BRDF Explorer shows it: log f_r of the fit
/// over θh (across) and θd (down) at φd = 90° — the slice in which every
/// in-plane geometry lies — for the half vector's azimuth along the warp and
/// along the weft, each measured row a dot at its (θh, θd).
pub struct Slice<'a> {
    /// The session.
    pub data: &'a SessionData,
    /// The fit.
    pub fit: &'a FitRecord,
    /// log10 f_r over (θh across, θd down) at φh = 0° and 90°.
    panels: [Grid; 2],
}

impl<'a> Slice<'a> {
    /// The slices of `fit`.
    pub fn new(data: &'a SessionData, fit: &'a FitRecord) -> Self {
        let grid = |phi_h: f64| {
            Grid::new(fit, 90, |u, v| {
                let (l, w) = crate::dataset::merl::directions(
                    (u * 90.0).to_radians(),
                    phi_h.to_radians(),
                    (v * 90.0).to_radians(),
                    std::f64::consts::FRAC_PI_2,
                );
                (l.z > 0.0 && w.z > 0.0).then_some((l, w))
            })
        };
        Slice {
            data,
            fit,
            panels: [grid(0.0), grid(90.0)],
        }
    }
}

/// The half/difference angles (θh, θd, φd) of a sample-frame (L, V), degrees.
pub fn half_difference(l: Vec3, v: Vec3) -> (f64, f64, f64) {
    let h = Vec3::new(l.x + v.x, l.y + v.y, l.z + v.z).normalized();
    let (th, ph) = h.to_polar_deg();
    // Rotate L into the frame where H is the pole: about z by −φh, then about y by −θh.
    let (sp, cp) = (-ph).to_radians().sin_cos();
    let a = Vec3::new(l.x * cp - l.y * sp, l.x * sp + l.y * cp, l.z);
    let (st, ct) = (-th).to_radians().sin_cos();
    let d = Vec3::new(a.x * ct + a.z * st, a.y, -a.x * st + a.z * ct);
    let (td, pd) = d.to_polar_deg();
    (th, td, pd.rem_euclid(180.0))
}

impl Plot for Slice<'_> {
    fn size(&self) -> (u32, u32) {
        (1200, 480)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let f = self.fit;
        let root = titled(
            root,
            &format!(
                "the joint {} fit as a half/difference image slice (φd = 90°), with the rows measured",
                f.model.name()
            ),
        )?;
        let range = log_range(self.panels.iter().flat_map(Grid::finite).map(|v| 10f64.powf(v)));
        let entries = [Entry::new(
            format!("{} row (θh, θd)", self.data.word()),
            Key::Dot(MEASURED),
        )];
        let plot = with_bar(&root, &entries, range)?;
        let cells = plot.split_evenly((1, 2));
        let captions = [
            (0.0, "half vector along the warp (φh = 0°)"),
            (90.0, "half vector along the weft (φh = 90°)"),
        ];
        for ((phi_h, area), grid) in captions.iter().zip(&cells).zip(&self.panels) {
            let mut chart = ChartBuilder::on(area)
                .caption(phi_h.1, ("sans-serif", 15))
                .margin(10)
                .x_label_area_size(34)
                .y_label_area_size(44)
                .build_cartesian_2d(0f64..90f64, 90f64..0f64)
                .map_err(err)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("θh (°)")
                .y_desc("θd (°)")
                .x_label_formatter(&super::tick)
                .y_label_formatter(&super::tick)
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(err)?;
            let (w, h) = chart.plotting_area().dim_in_pixel();
            let pixels = chart.plotting_area().strip_coord_spec();
            raster(&pixels, (0, 0), (w, h), |x, y| {
                let (u, v) = ((f64::from(x) + 0.5) / f64::from(w), (f64::from(y) + 0.5) / f64::from(h));
                Some(shade(grid.at(u, v), range))
            })?;
            // Rows whose half vector lies near this azimuth (within 10°, either way along it).
            let dots = self.data.points.iter().filter_map(|p| {
                let [ti, pi, to, po] = p.geometry;
                let (l, v) = (Vec3::from_polar_deg(ti, pi), Vec3::from_polar_deg(to, po));
                let h = Vec3::new(l.x + v.x, l.y + v.y, l.z + v.z).normalized();
                let (_, ph) = h.to_polar_deg();
                let d = (ph - phi_h.0).rem_euclid(180.0);
                (d.min(180.0 - d) <= 10.0 || h.to_polar_deg().0 < 1.0).then(|| {
                    let (th, td, _) = half_difference(l, v);
                    Circle::new((th, td), 2, MEASURED.filled())
                })
            });
            chart.draw_series(dots).map_err(err)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_difference_angles_invert_the_merl_directions() {
        for (th, ph, td, pd) in [
            (20.0f64, 30.0f64, 40.0f64, 90.0f64),
            (5.0, 200.0, 60.0, 10.0),
            (45.0, 0.0, 30.0, 135.0),
        ] {
            let (l, v) =
                crate::dataset::merl::directions(th.to_radians(), ph.to_radians(), td.to_radians(), pd.to_radians());
            let (a, b, c) = half_difference(l, v);
            assert!((a - th).abs() < 1e-9 && (b - td).abs() < 1e-9, "{a} {b} {c}");
            let d = (c - pd).rem_euclid(180.0);
            assert!(d.min(180.0 - d) < 1e-9, "φd {c} for {pd}");
        }
    }

    #[test]
    fn a_grid_reads_back_a_plane_exactly_and_holds_its_gaps() {
        let g = Grid {
            n: 4,
            values: (0..16).map(|k| f64::from(k % 4) + 10.0 * f64::from(k / 4)).collect(),
        };
        // Cell centres at (i + 0.5)/4: a plane is reproduced between them.
        assert!((g.at(0.375, 0.625) - (1.0 + 20.0)).abs() < 1e-12);
        assert!((g.at(0.5, 0.5) - (1.5 + 15.0)).abs() < 1e-12);
        let mut holed = g;
        holed.values[5] = f64::NAN;
        // Beside a gap: the nearest cell, which may be the gap itself.
        assert_eq!(holed.at(0.125, 0.125), 0.0);
        assert!(holed.at(0.375, 0.375).is_nan());
        assert_eq!(holed.at(0.625, 0.625), 22.0);
    }
}
