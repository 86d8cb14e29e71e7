//! What `calibrate` reports: per camera, per pass and phase, the bundle
//! adjustment, the clocks and the gauge; the leave-one-out residuals' CSV.

use anyhow::Context;
use ballrig_estimator::camera::Camera;
use std::collections::BTreeMap;
use std::path::Path;

/// One detection's leave-one-out residual: where the other cameras put the
/// ball, reprojected, and how fast the ball moved in the image there.
#[derive(Clone, Copy, Debug)]
pub struct Residual {
    pub cam: u8,
    pub t: f64,
    pub px: [f64; 2],
    pub predicted: [f64; 2],
    pub image_velocity: [f64; 2],
}

/// Leave-one-out residual of a camera: median and p90 (px), and how many.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Loo {
    pub median: Option<f64>,
    pub p90: Option<f64>,
    pub n: usize,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Flight {
    pub launch_t: f64,
    pub launch: [f64; 3],
    pub first_bounce_t: Option<f64>,
    pub first_bounce: Option<[f64; 3]>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct CameraReport {
    pub before: Loo,
    pub after: Loo,
    pub correspondences: usize,
    pub reinitialised: bool,
    /// Why the camera was never refined although it saw the ball (too few
    /// views of it during the flights): its calibration is the recorded
    /// one, and calibrate fails.
    pub left_as_recorded: Option<String>,
    pub rotation_change_deg: f64,
    pub center_change_m: f64,
    pub clock_offset_ms: f64,
    /// Focal length change from the recorded one, %.
    pub focal_change_pct: f64,
}

impl CameraReport {
    /// Why the refined calibration is worse for this camera than the
    /// recorded one, if it is: its leave-one-out median grew by more than
    /// 10 % (or is over 5 px where there was none before), or it explains
    /// fewer than half the detections it explained before (none at all
    /// included): a camera the refinement lost is not an improvement.
    pub fn worse(&self) -> Option<String> {
        let (b, a) = (&self.before, &self.after);
        if b.n > 0 && a.n == 0 {
            return Some(format!("lost every residual ({} before)", b.n));
        }
        if 2 * a.n < b.n {
            return Some(format!("{} residuals of {} before", a.n, b.n));
        }
        match (b.median, a.median) {
            (Some(bm), Some(am)) if am > bm * 1.1 => Some(format!("median {bm:.2} -> {am:.2} px")),
            (None, Some(am)) if am > 5.0 => Some(format!("median {am:.2} px, none before")),
            _ => None,
        }
    }
}

/// Rounds of one kind in a pass, and how far the cameras moved in the
/// last of them.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Phase {
    /// `views` (the other cameras' views) or `flights` (the smoothed
    /// flights).
    pub against: &'static str,
    pub rounds: usize,
    pub converged: bool,
    /// Its last round made the typical camera worse and was undone.
    pub undone: bool,
    /// How far the cameras moved in its last round.
    pub moved_deg: f64,
    pub moved_m: f64,
    /// The typical camera's leave-one-out median after it (px; measured
    /// only when rounds run until converged).
    pub typical_px: Option<f64>,
}

/// One pass: its rounds, then the levelling it found.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Pass {
    /// `recorded` or `levelled`.
    pub world: &'static str,
    pub phases: Vec<Phase>,
    pub levelled_deg: f64,
    pub levelled_m: f64,
}

/// The joint bundle adjustment: its size, its time, and what it changed.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BundleReport {
    pub flights: usize,
    pub states: usize,
    pub unknowns: usize,
    /// Stored entries of the normal matrix's lower triangle.
    pub nonzeros: usize,
    pub iterations: usize,
    /// The adjustment alone (both runs where it measures the detections'
    /// noise; not the smoothing before it nor the re-tracking after it), s.
    pub seconds: f64,
    pub cost_before: f64,
    pub cost_after: f64,
    /// The typical camera's leave-one-out median before and after (px).
    pub typical_before_px: f64,
    pub typical_after_px: f64,
    /// How far it moved the cameras (largest over them).
    pub moved_deg: f64,
    pub moved_m: f64,
    /// It made the typical camera worse and was undone.
    pub undone: bool,
    /// With `--time-offsets`: the detections' pixel noise as a first
    /// adjustment's residuals show it (a robust std, px); the adjustment
    /// reported here weighed them by it. None without.
    pub pixel_noise_px: Option<f64>,
    /// The pixel noise the adjustment weighed the projections by (px).
    pub pixel_sigma_px: f64,
    /// The flights' own drag coefficients and lift scales it found:
    /// smallest, median and largest of each (None where held).
    pub drag_coefficient: Option<[f64; 3]>,
    pub lift_scale: Option<[f64; 3]>,
    /// With `--time-offsets`: each refined camera's clock's std at the
    /// solution (ms; from the adjustment's Gauss-Newton covariance, against
    /// the reference camera).
    pub clock_std_ms: BTreeMap<String, f64>,
    /// With `--time-offsets`: the same cameras' clocks' covariance (ms^2),
    /// for what their std alone does not say (two cameras' difference, a
    /// whole wall's offset); None without.
    pub clock_covariance_ms2: Option<ClockCovariance>,
}

/// A covariance of some cameras' clocks (ms^2), rows and columns in the
/// order of `cameras`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ClockCovariance {
    pub cameras: Vec<String>,
    pub ms2: Vec<Vec<f64>>,
}

/// The rig's horizontal position and heading, taken from the recorded
/// calibration (`gauge`): how far the refined rig was turned and shifted
/// onto it, which cameras agree with the record and held it there, and
/// which moved from it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct GaugeReport {
    pub turn_deg: f64,
    pub shift_m: [f64; 2],
    pub held_by: Vec<String>,
    pub moved_from_record: Vec<String>,
    /// The agreeing cameras' largest horizontal distance from where they
    /// were recorded, after (m).
    pub agree_within_m: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// Whether the camera groups were reconciled first, and why.
    pub reconcile: bool,
    pub reconcile_why: String,
    pub passes: Vec<Pass>,
    pub bundle: Option<BundleReport>,
    pub gauge: Option<GaugeReport>,
    /// With `--time-offsets`: the camera whose clock the others' offsets
    /// are measured against (held at 0; a common offset of every clock is
    /// not observable).
    pub clock_reference: Option<String>,
    pub cameras: BTreeMap<String, CameraReport>,
    pub flights: Vec<Flight>,
    pub bounce_points: Vec<[f64; 3]>,
    /// Court plane fit over the last pass's bounces: RMS (m) and tilt
    /// (deg) in that pass's world (the recorded one, or the levelled one
    /// it went on in), and its height under that world's origin (m).
    pub plane_rms_m: Option<f64>,
    pub plane_tilt_deg: Option<f64>,
    /// The fitted tilt in standard errors from level, and whether the
    /// world was turned to it (more than `plan::TILT_SIGMAS`); if not, the
    /// court is level in the world as it stood and only its height moved.
    pub plane_tilt_sigmas: Option<f64>,
    pub plane_tilt_levelled: bool,
    /// Height under the origin of the plane levelled to (m).
    pub plane_height_m: Option<f64>,
    /// The bounces lie near a line: only the tilt along it was fitted.
    pub plane_along_a_line: bool,
    /// Bounce points left out of the plane fit as outliers.
    pub plane_outliers: usize,
}

/// Smallest, median and largest of the flights' coefficient `k` (None
/// where they were not adjusted).
pub(super) fn spread(c: &Option<Vec<[f64; 2]>>, k: usize) -> Option<[f64; 3]> {
    let mut v: Vec<f64> = c.iter().flatten().map(|c| c[k]).collect();
    v.sort_by(f64::total_cmp);
    Some([*v.first()?, v[v.len() / 2], *v.last()?])
}

/// The leave-one-out residuals as CSV, one detection per line.
pub(super) fn write_residuals(path: &Path, rows: &[Residual]) -> anyhow::Result<()> {
    use std::io::Write;
    let ctx = || format!("{}", path.display());
    let mut w = std::io::BufWriter::new(std::fs::File::create(path).with_context(ctx)?);
    writeln!(w, "camera,t_s,u,v,u_loo,v_loo,du_px_s,dv_px_s").with_context(ctx)?;
    for r in rows {
        writeln!(
            w,
            "{},{:.6},{:.3},{:.3},{:.3},{:.3},{:.1},{:.1}",
            r.cam,
            r.t,
            r.px[0],
            r.px[1],
            r.predicted[0],
            r.predicted[1],
            r.image_velocity[0],
            r.image_velocity[1]
        )
        .with_context(ctx)?;
    }
    w.flush().with_context(ctx)?;
    Ok(())
}

/// What calibrate did to each camera.
pub(super) fn camera_reports(
    recorded: &[Camera],
    cams: &[Camera],
    before: &BTreeMap<u8, Loo>,
    after: &BTreeMap<u8, Loo>,
    offsets: &BTreeMap<u8, f64>,
    counts: &[usize],
    reinit: &[bool],
) -> BTreeMap<String, CameraReport> {
    let mut cameras = BTreeMap::new();
    for (i, c) in cams.iter().enumerate() {
        let r0 = &recorded[i];
        cameras.insert(
            format!("camera_{}", c.id),
            CameraReport {
                before: before.get(&c.id).copied().unwrap_or_default(),
                after: after.get(&c.id).copied().unwrap_or_default(),
                correspondences: counts[i],
                reinitialised: reinit[i],
                left_as_recorded: None,
                rotation_change_deg: r0.rotation.angle_to(&c.rotation).to_degrees(),
                center_change_m: (c.center - r0.center).norm(),
                clock_offset_ms: offsets.get(&c.id).copied().unwrap_or(0.0) * 1e3,
                focal_change_pct: (c.intrinsics.fx / r0.intrinsics.fx - 1.0) * 100.0,
            },
        );
    }
    cameras
}

/// A leave-one-out median and p90 (px) and its count, as the table shows it.
fn loo(l: &Loo) -> String {
    match (l.median, l.p90) {
        (Some(m), Some(p)) => format!("{m:8.2} {p:8.2} {:6}", l.n),
        _ => format!("{:>8} {:>8} {:6}", "-", "-", l.n),
    }
}

impl Report {
    /// What `calibrate` prints: how it went, each camera, the court
    /// plane; `no_level` as asked, `out` the session written.
    pub fn text(&self, no_level: bool, out: &Path) -> String {
        use std::fmt::Write as _;
        let r = self;
        let mut text = String::new();
        // Writing to a String cannot fail.
        macro_rules! say {
                ($($t:tt)*) => {{
                    let _ = writeln!(text, $($t)*);
                }};
            }
        say!(
            "reconcile the camera groups first: {} ({})",
            if r.reconcile { "yes" } else { "no" },
            r.reconcile_why
        );
        for (i, p) in r.passes.iter().enumerate() {
            let phases: Vec<String> = p
                .phases
                .iter()
                .map(|ph| {
                    format!(
                        "{} round{} against the {}{}{}{}",
                        ph.rounds,
                        if ph.rounds == 1 { "" } else { "s" },
                        if ph.against == "views" {
                            "other cameras' views"
                        } else {
                            "smoothed flights"
                        },
                        if ph.converged { ", converged" } else { "" },
                        if ph.undone {
                            " (the last undone: it made the typical camera worse)"
                        } else {
                            ""
                        },
                        ph.typical_px
                            .map_or(String::new(), |t| format!(", typical camera {t:.2} px"))
                    )
                })
                .collect();
            say!(
                "pass {} in the {} world: {}; levelling {:.2} deg, {:.3} m",
                i + 1,
                p.world,
                phases.join(", "),
                p.levelled_deg,
                p.levelled_m
            );
        }
        if let Some(b) = &r.bundle {
            say!(
                "joint bundle adjustment: {} flights, {} states, {} unknowns, {} stored entries; {} iterations in {:.1} s; cost {:.0} -> {:.0}; typical camera {:.3} -> {:.3} px; cameras moved up to {:.3} deg / {:.1} mm{}",
                b.flights, b.states, b.unknowns, b.nonzeros, b.iterations, b.seconds, b.cost_before, b.cost_after,
                b.typical_before_px, b.typical_after_px, b.moved_deg, b.moved_m * 1e3,
                if b.undone { " (undone: it made the typical camera worse)" } else { "" }
            );
            if let Some(s) = b.pixel_noise_px {
                say!(
                    "  the detections' noise by the adjustment's residuals {s:.3} px (a robust std): adjusted again weighing them by it"
                );
            }
            if let (Some(d), Some(l)) = (b.drag_coefficient, b.lift_scale) {
                say!(
                    "  the flights' own drag coefficients {:.3} / {:.3} / {:.3} and lift scales {:.2} / {:.2} / {:.2} (smallest / median / largest)",
                    d[0], d[1], d[2], l[0], l[1], l[2]
                );
            }
            if !b.clock_std_ms.is_empty() {
                let sd: Vec<String> = b
                    .clock_std_ms
                    .iter()
                    .map(|(n, s)| format!("{n} {s:.3}"))
                    .collect();
                say!(
                    "  the clocks' std against {} (ms; the adjustment's covariance): {}",
                    r.clock_reference
                        .as_deref()
                        .unwrap_or("the reference camera"),
                    sd.join(", ")
                );
            }
        }
        if let Some(g) = &r.gauge {
            say!(
                "the rig's horizontal position and heading (which the ball does not see) from the recorded calibration: turned {:.3} deg, shifted ({:.1}, {:.1}) mm onto {} (within {:.1} mm of where recorded){}",
                g.turn_deg,
                g.shift_m[0] * 1e3,
                g.shift_m[1] * 1e3,
                g.held_by.join(", "),
                g.agree_within_m * 1e3,
                if g.moved_from_record.is_empty() {
                    String::new()
                } else {
                    format!("; moved from the record: {}", g.moved_from_record.join(", "))
                }
            );
        }
        say!("leave-one-out residual (px)   before: median      p90      n   after: median      p90      n   moved deg / m   clock ms");
        for (name, c) in &r.cameras {
            say!(
                "  {name:<12}                {}           {}   {:6.2} / {:5.2}   {:7.2}{}",
                loo(&c.before),
                loo(&c.after),
                c.rotation_change_deg,
                c.center_change_m,
                c.clock_offset_ms,
                if c.reinitialised {
                    "  (re-initialised by RANSAC)"
                } else {
                    ""
                }
            );
        }
        say!("flights: {}", r.flights.len());
        for f in &r.flights {
            let b = match (f.first_bounce_t, f.first_bounce) {
                (Some(t), Some(p)) => format!(
                    "first bounce {t:.3} s at ({:.2}, {:.2}, {:.3})",
                    p[0], p[1], p[2]
                ),
                _ => "no bounce found".into(),
            };
            say!(
                "  launch {:.3} s at ({:.2}, {:.2}, {:.2}); {b}",
                f.launch_t,
                f.launch[0],
                f.launch[1],
                f.launch[2]
            );
        }
        match (r.plane_rms_m, r.plane_tilt_deg, r.plane_height_m) {
            (Some(rms), Some(tilt), Some(h)) => say!(
                "court plane over {} bounces{}: fit RMS {:.1} mm, tilt {:.2} deg, {:.3} m at the origin (the last pass's world){}",
                r.bounce_points.len() - r.plane_outliers,
                if r.plane_outliers > 0 {
                    format!(" ({} more left out as outliers)", r.plane_outliers)
                } else {
                    String::new()
                },
                rms * 1e3,
                tilt,
                h,
                match (no_level, r.plane_tilt_levelled) {
                    (true, _) => String::new(),
                    (false, true) => format!(
                        " ({:.1} standard errors from level); world levelled to it (z = 0, z up)",
                        r.plane_tilt_sigmas.unwrap_or(f64::NAN)
                    ),
                    (false, false) => format!(
                        "; a tilt of {:.1} standard errors is not resolved (more than {} needed): the court is level in this world, moved to z = 0",
                        r.plane_tilt_sigmas.unwrap_or(f64::NAN),
                        crate::calibrate::plan::TILT_SIGMAS
                    ),
                }
            ),
            _ => say!(
                "court plane: {} bounces found, fewer than {}; world not levelled",
                r.bounce_points.len(),
                crate::calibrate::MIN_BOUNCES
            ),
        }
        if r.plane_along_a_line {
            say!(
                "  (the bounces lie near one line: the tilt across it is not observable and is taken as 0)"
            );
        }
        say!(
            "{}: calibration written (the previous one in its metadata)",
            out.display()
        );
        text
    }
}

#[cfg(test)]
mod tests {
    use super::{CameraReport, Loo};

    fn report(before: (Option<f64>, usize), after: (Option<f64>, usize)) -> CameraReport {
        let loo = |(median, n)| Loo {
            median,
            p90: median,
            n,
        };
        CameraReport {
            before: loo(before),
            after: loo(after),
            correspondences: 0,
            reinitialised: false,
            left_as_recorded: None,
            rotation_change_deg: 0.0,
            center_change_m: 0.0,
            clock_offset_ms: 0.0,
            focal_change_pct: 0.0,
        }
    }

    #[test]
    fn a_camera_is_worse_when_its_residuals_grow_or_it_is_lost() {
        assert_eq!(report((Some(8.0), 200), (Some(1.3), 210)).worse(), None);
        assert_eq!(report((Some(1.0), 200), (Some(1.09), 200)).worse(), None);
        // The pose camera sees no ball, before or after.
        assert_eq!(report((None, 0), (None, 0)).worse(), None);
        assert_eq!(report((None, 0), (Some(1.8), 249)).worse(), None);
        let why = |b, a| report(b, a).worse().unwrap();
        assert_eq!(
            why((Some(1.0), 200), (Some(1.2), 200)),
            "median 1.00 -> 1.20 px"
        );
        assert_eq!(
            why((None, 0), (Some(91.2), 18)),
            "median 91.20 px, none before"
        );
        assert_eq!(
            why((Some(62.1), 213), (None, 0)),
            "lost every residual (213 before)"
        );
        assert_eq!(
            why((Some(91.0), 206), (Some(36.7), 8)),
            "8 residuals of 206 before"
        );
    }
}
