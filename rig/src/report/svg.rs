//! Small self-contained SVG charts for the HTML report (no plotting
//! dependency: bars, lines and points on linear or log axes).
//!
//! Every chart has the same parts, each in its own group so a browser test
//! can find them: the plot area (`rect.plot-area`), the data
//! (`g.data`, clipped to the plot area), the axes with ticks on round 1-2-5
//! steps, and the legend (`g.legend`, one `g.entry` per series) below the
//! axes, where no data can be.

use std::fmt::Write;

pub const PALETTE: [&str; 6] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
];

/// Height of one legend row, px.
const LEGEND_ROW: f64 = 15.0;
/// Space between the plot area's right edge and the chart's.
const RIGHT: f64 = 28.0;
/// Space above the plot area (the title).
const TOP: f64 = 22.0;

/// Text for SVG and HTML: `&`, `<`, `>` and quotes escaped.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// One axis: its range and scale.
#[derive(Clone, Copy, Debug)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub log: bool,
}

impl Axis {
    pub fn linear(lo: f64, hi: f64) -> Self {
        Self { lo, hi, log: false }
    }
    pub fn log(lo: f64, hi: f64) -> Self {
        Self { lo, hi, log: true }
    }
    /// Position in [0, 1] along the axis.
    fn frac(&self, v: f64) -> f64 {
        let (lo, hi, v) = if self.log {
            let l = |x: f64| x.max(1e-12).log10();
            (l(self.lo), l(self.hi), l(v))
        } else {
            (self.lo, self.hi, v)
        };
        (v - lo) / (hi - lo).max(1e-12)
    }
    /// Tick values within the range: 1-2-5 steps on a linear axis; on a log
    /// axis the decades, with 2 and 5 of each when fewer than three decades
    /// are shown.
    pub fn ticks(&self) -> Vec<f64> {
        let inside = |t: &f64| *t >= self.lo * (1.0 - 1e-9) && *t <= self.hi * (1.0 + 1e-9);
        if self.log {
            let (a, b) = (
                self.lo.max(1e-12).log10().floor() as i32,
                self.hi.max(1e-12).log10().ceil() as i32,
            );
            let decades = (self.hi / self.lo.max(1e-12)).log10();
            let mults: &[f64] = if decades < 3.0 {
                &[1.0, 2.0, 5.0]
            } else {
                &[1.0]
            };
            (a..=b)
                .flat_map(|e| mults.iter().map(move |m| m * 10f64.powi(e)))
                .filter(inside)
                .collect()
        } else {
            let step = nice_step(self.hi - self.lo);
            let first = (self.lo / step).ceil() as i64;
            let last = (self.hi / step + 1e-9).floor() as i64;
            // Rounded to the step's digits: 3 x 0.2 is 0.6, not 0.6000000000000001.
            let scale = 10f64.powi(1 - step.log10().floor() as i32);
            (first..=last)
                .map(|k| (k as f64 * step * scale).round() / scale)
                .collect()
        }
    }
}

/// The smallest 1-2-5 step that cuts `range` into at most 7 intervals.
pub fn nice_step(range: f64) -> f64 {
    if range.is_nan() || range <= 0.0 {
        return 1.0;
    }
    let e = 10f64.powf((range / 7.0).log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * e)
        .find(|step| range / step <= 7.0 + 1e-9)
        .unwrap_or(10.0 * e)
}

/// A tick label: as many decimals as the tick's own digits need (0.25,
/// 0.5, 2, 500, 0.002).
pub fn tick_label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    for d in 0..=6 {
        let s = format!("{v:.d$}");
        if (s.parse::<f64>().unwrap_or(f64::NAN) - v).abs() <= v.abs() * 1e-9 {
            return s;
        }
    }
    format!("{v:e}")
}

/// A chart's frame: its size, margins and axes.
pub struct Frame {
    pub w: f64,
    /// Height of the chart above the legend.
    pub h: f64,
    pub left: f64,
    pub bottom: f64,
    pub x: Axis,
    pub y: Axis,
}

impl Frame {
    fn px(&self, x: f64) -> f64 {
        self.left + self.x.frac(x) * (self.w - self.left - RIGHT)
    }
    fn py(&self, y: f64) -> f64 {
        (self.h - self.bottom) - self.y.frac(y) * (self.h - self.bottom - TOP)
    }

    /// Opens the chart: the svg element sized for `legend_rows`, title,
    /// axes, y ticks, and x ticks unless the x axis is categorical; opens
    /// the data group (close it with [`Frame::legend`]).
    fn open(&self, s: &mut String, id: &str, labels: [&str; 3], x_ticks: bool, legend_rows: usize) {
        let [title, xlabel, ylabel] = labels;
        let total = self.h + LEGEND_ROW * legend_rows as f64 + 6.0;
        let _ = write!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" class="chart" width="{}" height="{total}" font-family="sans-serif" font-size="11">"#,
            self.w
        );
        let _ = write!(
            s,
            r#"<text class="title" x="{}" y="14" font-size="13" font-weight="bold">{}</text>"#,
            self.left,
            esc(title)
        );
        let (x0, y0, x1, y1) = (self.left, self.h - self.bottom, self.w - RIGHT, TOP);
        let _ = write!(
            s,
            r##"<defs><clipPath id="{id}"><rect x="{x0}" y="{y1}" width="{}" height="{}"/></clipPath></defs><rect class="plot-area" x="{x0}" y="{y1}" width="{}" height="{}" fill="none"/>"##,
            x1 - x0,
            y0 - y1,
            x1 - x0,
            y0 - y1
        );
        let _ = write!(
            s,
            r##"<line x1="{x0}" y1="{y0}" x2="{x1}" y2="{y0}" stroke="#333"/><line x1="{x0}" y1="{y0}" x2="{x0}" y2="{y1}" stroke="#333"/>"##
        );
        let _ = write!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            (x0 + x1) / 2.0,
            self.h - 6.0,
            esc(xlabel)
        );
        let _ = write!(
            s,
            r#"<text x="12" y="{0}" transform="rotate(-90 12 {0})" text-anchor="middle">{1}</text>"#,
            (y0 + y1) / 2.0,
            esc(ylabel)
        );
        s.push_str(r#"<g class="ticks">"#);
        for t in self.y.ticks() {
            let y = self.py(t);
            let _ = write!(
                s,
                r##"<line x1="{}" y1="{y:.1}" x2="{x0}" y2="{y:.1}" stroke="#333"/><line x1="{x0}" y1="{y:.1}" x2="{x1}" y2="{y:.1}" stroke="#eee"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##,
                x0 - 4.0,
                x0 - 6.0,
                y + 4.0,
                tick_label(t)
            );
        }
        if x_ticks {
            for t in self.x.ticks() {
                let x = self.px(t);
                let _ = write!(
                    s,
                    r##"<line x1="{x:.1}" y1="{y0}" x2="{x:.1}" y2="{}" stroke="#333"/><text x="{x:.1}" y="{}" text-anchor="middle">{}</text>"##,
                    y0 + 4.0,
                    y0 + 15.0,
                    tick_label(t)
                );
            }
        }
        s.push_str("</g>");
        let _ = write!(s, r#"<g class="data" clip-path="url(#{id})">"#);
    }

    /// Closes the data group, draws the legend below the axes (one row per
    /// entry: nothing of the data is there) and closes the chart.
    fn legend<'a>(&self, s: &mut String, entries: impl Iterator<Item = (usize, &'a str)>) {
        s.push_str(r#"</g><g class="legend">"#);
        for (row, (colour, name)) in entries.enumerate() {
            let y = self.h + LEGEND_ROW * row as f64;
            let _ = write!(
                s,
                r#"<g class="entry"><rect x="{}" y="{}" width="10" height="10" fill="{}"/><text x="{}" y="{}">{}</text></g>"#,
                self.left,
                y,
                PALETTE[colour % 6],
                self.left + 14.0,
                y + 9.0,
                esc(name)
            );
        }
        s.push_str("</g></svg>");
    }
}

/// A clip-path id unique to the chart in the page (its title and series
/// names hashed, so the same report is the same bytes).
fn chart_id<'a>(title: &'a str, names: impl Iterator<Item = &'a str>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in std::iter::once(title)
        .chain(names)
        .flat_map(|n| n.bytes().chain([0]))
    {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    format!("clip{h:016x}")
}

/// Lower and upper ends of a log axis holding `lo..=hi` (both > 0), out to
/// the 1-2-5 values around them.
fn log_range(lo: f64, hi: f64) -> (f64, f64) {
    let down = |v: f64| {
        let e = 10f64.powf(v.log10().floor());
        [5.0, 2.0, 1.0]
            .iter()
            .map(|m| m * e)
            .find(|t| *t <= v)
            .unwrap_or(e)
    };
    let up = |v: f64| {
        let e = 10f64.powf(v.log10().floor());
        [1.0, 2.0, 5.0, 10.0]
            .iter()
            .map(|m| m * e)
            .find(|t| *t >= v)
            .unwrap_or(10.0 * e)
    };
    let (a, b) = (down(lo.max(1e-12)), up(hi.max(1e-12)));
    if b > a {
        (a, b)
    } else {
        (a, a * 10.0)
    }
}

/// Upper end of a linear axis from 0 holding `hi`: the next 1-2-5 tick.
fn linear_top(hi: f64) -> f64 {
    let step = nice_step(hi.max(1e-12));
    (hi / step - 1e-9).ceil().max(1.0) * step
}

/// Grouped bars: `groups` along x (e.g. stages), one bar per series.
pub fn bars(
    title: &str,
    ylabel: &str,
    groups: &[&str],
    series: &[(String, Vec<Option<f64>>)],
    log_y: bool,
) -> String {
    let vals = || series.iter().flat_map(|(_, v)| v.iter().flatten().copied());
    let max = vals().fold(1e-3f64, f64::max);
    let min = vals().filter(|v| *v > 0.0).fold(max, f64::min);
    let f = Frame {
        w: 560.0,
        h: 260.0,
        left: 55.0,
        bottom: 40.0,
        x: Axis::linear(0.0, groups.len() as f64),
        y: if log_y {
            let (a, b) = log_range(min, max);
            Axis::log(a, b)
        } else {
            Axis::linear(0.0, linear_top(max))
        },
    };
    let mut s = String::new();
    let id = chart_id(title, series.iter().map(|(n, _)| n.as_str()));
    f.open(&mut s, &id, [title, "stage", ylabel], false, series.len());
    let n = series.len().max(1) as f64;
    let base = f.py(f.y.lo);
    for (g, _) in groups.iter().enumerate() {
        for (k, (name, vals)) in series.iter().enumerate() {
            if let Some(Some(v)) = vals.get(g) {
                let x = f.px(g as f64 + 0.1 + 0.8 * k as f64 / n);
                let w = f.px(0.8 / n) - f.px(0.0) - 1.0;
                let y = f.py(*v);
                let _ = write!(
                    s,
                    r#"<rect x="{x:.1}" y="{y:.1}" width="{w:.1}" height="{:.1}" fill="{}"><title>{}: {v:.4}</title></rect>"#,
                    (base - y).max(0.0),
                    PALETTE[k % 6],
                    esc(name)
                );
            }
        }
    }
    // The group labels are the x axis's ticks (categorical).
    s.push_str(r#"</g><g class="ticks">"#);
    for (g, name) in groups.iter().enumerate() {
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{}" text-anchor="middle">{}</text>"#,
            f.px(g as f64 + 0.5),
            f.h - f.bottom + 15.0,
            esc(name)
        );
    }
    // Close the ticks; re-open an (empty) group for `legend` to close.
    s.push_str("</g><g>");
    f.legend(
        &mut s,
        series.iter().enumerate().map(|(k, (n, _))| (k, n.as_str())),
    );
    s
}

/// Lines through (x, y) points, each axis linear or log.
pub fn lines(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[(String, Vec<(f64, f64)>)],
    (log_x, log_y): (bool, bool),
) -> String {
    let pts = || series.iter().flat_map(|(_, v)| v.iter().copied());
    let range = |log: bool, pick: fn((f64, f64)) -> f64| {
        let vals = pts()
            .map(pick)
            .filter(|v| v.is_finite() && (!log || *v > 0.0));
        let (lo, hi) = vals.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
        if lo > hi {
            return if log {
                Axis::log(1.0, 10.0)
            } else {
                Axis::linear(0.0, 1.0)
            };
        }
        if log {
            let (a, b) = log_range(lo, hi);
            Axis::log(a, b)
        } else if lo >= 0.0 && lo < 0.5 * hi {
            Axis::linear(0.0, linear_top(hi))
        } else {
            let step = nice_step((hi - lo).max(1e-9));
            Axis::linear((lo / step).floor() * step, (hi / step).ceil() * step)
        }
    };
    let f = Frame {
        w: 560.0,
        h: 260.0,
        left: 55.0,
        bottom: 40.0,
        x: range(log_x, |p| p.0),
        y: range(log_y, |p| p.1),
    };
    let mut s = String::new();
    let id = chart_id(title, series.iter().map(|(n, _)| n.as_str()));
    f.open(&mut s, &id, [title, xlabel, ylabel], true, series.len());
    for (k, (_, v)) in series.iter().enumerate() {
        let path: Vec<String> = v
            .iter()
            .filter(|&&(x, y)| (!log_x || x > 0.0) && (!log_y || y > 0.0))
            .map(|&(x, y)| format!("{:.1},{:.1}", f.px(x), f.py(y)))
            .collect();
        let _ = write!(
            s,
            r#"<polyline fill="none" stroke="{}" stroke-width="1.5" points="{}"/>"#,
            PALETTE[k % 6],
            path.join(" ")
        );
    }
    f.legend(
        &mut s,
        series.iter().enumerate().map(|(k, (n, _))| (k, n.as_str())),
    );
    s
}

/// A labelled set of points: (label, colour index, marker 'o' or 'x', points).
pub type PointSet = (String, usize, char, Vec<(f64, f64)>);

/// Points in a plane (a court view), with the singles and doubles court
/// and the net; points outside the view are clipped.
pub fn court(title: &str, xr: (f64, f64), yr: (f64, f64), sets: &[PointSet]) -> String {
    let f = Frame {
        w: 560.0,
        h: 300.0,
        left: 45.0,
        bottom: 35.0,
        x: Axis::linear(xr.0, xr.1),
        y: Axis::linear(yr.0, yr.1),
    };
    let mut s = String::new();
    let id = chart_id(title, sets.iter().map(|p| p.0.as_str()));
    f.open(
        &mut s,
        &id,
        [title, "x along the court (m)", "y (m)"],
        true,
        sets.len(),
    );
    // Court lines: baselines +-11.885, singles sidelines +-4.115, net.
    let r = |x0: f64, y0: f64, x1: f64, y1: f64| {
        format!(
            r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="#999"/>"##,
            f.px(x0),
            f.py(y1),
            f.px(x1) - f.px(x0),
            f.py(y0) - f.py(y1)
        )
    };
    s.push_str(&r(-11.885, -5.485, 11.885, 5.485));
    s.push_str(&r(-11.885, -4.115, 11.885, 4.115));
    let _ = write!(
        s,
        r##"<line x1="{0}" y1="{1}" x2="{0}" y2="{2}" stroke="#555" stroke-width="2"/>"##,
        f.px(0.0),
        f.py(yr.0),
        f.py(yr.1)
    );
    for (_, c, m, pts) in sets {
        for &(x, y) in pts {
            let (px, py) = (f.px(x), f.py(y));
            if *m == 'x' {
                let _ = write!(
                    s,
                    r#"<path d="M{:.1} {:.1}L{:.1} {:.1}M{:.1} {:.1}L{:.1} {:.1}" stroke="{}" stroke-width="1.5"/>"#,
                    px - 3.0,
                    py - 3.0,
                    px + 3.0,
                    py + 3.0,
                    px - 3.0,
                    py + 3.0,
                    px + 3.0,
                    py - 3.0,
                    PALETTE[c % 6]
                );
            } else {
                let _ = write!(
                    s,
                    r#"<circle cx="{px:.1}" cy="{py:.1}" r="3" fill="{}"/>"#,
                    PALETTE[c % 6]
                );
            }
        }
    }
    f.legend(&mut s, sets.iter().map(|(l, c, _, _)| (*c, l.as_str())));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_ticks_step_by_1_2_5() {
        // The CDF's old ticks were 0.262 / 0.524 / 0.787 (range / 4).
        assert_eq!(
            Axis::linear(0.0, 1.05).ticks(),
            vec![0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
        );
        assert_eq!(Axis::linear(0.0, 37.0).ticks(), vec![0.0, 10.0, 20.0, 30.0]);
        assert_eq!(
            Axis::linear(-13.0, 19.0).ticks(),
            vec![-10.0, -5.0, 0.0, 5.0, 10.0, 15.0]
        );
        for (lo, hi) in [(0.0, 0.0031), (2.0, 9.0), (0.0, 1234.0), (-7.0, 7.0)] {
            let t = Axis::linear(lo, hi).ticks();
            assert!((3..=11).contains(&t.len()), "{lo}..{hi}: {t:?}");
            let step = t[1] - t[0];
            let m = step / 10f64.powf(step.log10().floor());
            assert!(
                [1.0, 2.0, 5.0].iter().any(|k| (m - k).abs() < 1e-9),
                "{lo}..{hi}: step {step}"
            );
        }
    }

    #[test]
    fn log_ticks_are_decades_with_2_and_5_on_short_ranges() {
        assert_eq!(
            Axis::log(0.005, 2.0).ticks(),
            vec![0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0]
        );
        assert_eq!(
            Axis::log(1.0, 1e5).ticks(),
            vec![1.0, 10.0, 100.0, 1e3, 1e4, 1e5]
        );
        assert_eq!(log_range(0.0087, 1.29), (0.005, 2.0));
    }

    #[test]
    fn tick_labels_carry_the_digits_they_need() {
        let l: Vec<String> = [0.0, 0.2, 0.25, 2.0, 500.0, 0.005, 1e4]
            .iter()
            .map(|v| tick_label(*v))
            .collect();
        assert_eq!(l, ["0", "0.2", "0.25", "2", "500", "0.005", "10000"]);
    }

    #[test]
    fn names_are_escaped_and_legends_sit_below_the_plot_area() {
        let s = lines(
            "a <b> & c",
            "x",
            "y",
            &[("run|<i>\"q\"".into(), vec![(1.0, 2.0), (10.0, 3.0)])],
            (true, false),
        );
        assert!(s.contains("a &lt;b&gt; &amp; c") && s.contains("run|&lt;i&gt;&quot;q&quot;"));
        assert!(!s.contains("<i>") && !s.contains("<b>"));
        let after = s
            .split(r#"<g class="entry"><rect x="55" y=""#)
            .nth(1)
            .unwrap();
        let legend_y: f64 = after[..after.find('"').unwrap()].parse().unwrap();
        assert!(
            legend_y >= 260.0,
            "legend at {legend_y}, the plot ends at 220"
        );
    }
}
