//! Small self-contained SVG charts for the HTML report (no plotting
//! dependency: bars, lines and points on linear or log axes).

use std::fmt::Write;

pub const PALETTE: [&str; 6] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

pub struct Frame {
    pub w: f64,
    pub h: f64,
    pub left: f64,
    pub bottom: f64,
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub log_y: bool,
}

impl Frame {
    fn px(&self, x: f64) -> f64 {
        self.left + (x - self.x.0) / (self.x.1 - self.x.0).max(1e-12) * (self.w - self.left - 10.0)
    }
    fn py(&self, y: f64) -> f64 {
        let (lo, hi, v) = if self.log_y {
            (
                self.y.0.max(1e-9).log10(),
                self.y.1.max(1e-9).log10(),
                y.max(1e-9).log10(),
            )
        } else {
            (self.y.0, self.y.1, y)
        };
        (self.h - self.bottom) - (v - lo) / (hi - lo).max(1e-12) * (self.h - self.bottom - 20.0)
    }

    fn axes(&self, s: &mut String, title: &str, xlabel: &str, ylabel: &str) {
        let _ = write!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}" font-family="sans-serif" font-size="11">"#,
            self.w, self.h
        );
        let _ = write!(
            s,
            r#"<text x="{}" y="13" font-size="13" font-weight="bold">{}</text>"#,
            self.left,
            esc(title)
        );
        let (x0, y0, x1, y1) = (self.left, self.h - self.bottom, self.w - 10.0, 20.0);
        let _ = write!(
            s,
            r##"<line x1="{x0}" y1="{y0}" x2="{x1}" y2="{y0}" stroke="#333"/><line x1="{x0}" y1="{y0}" x2="{x0}" y2="{y1}" stroke="#333"/>"##
        );
        let _ = write!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            (x0 + x1) / 2.0,
            self.h - 4.0,
            esc(xlabel)
        );
        let _ = write!(
            s,
            r#"<text x="12" y="{}" transform="rotate(-90 12 {})" text-anchor="middle">{}</text>"#,
            (y0 + y1) / 2.0,
            (y0 + y1) / 2.0,
            esc(ylabel)
        );
        // y ticks
        let ticks: Vec<f64> = if self.log_y {
            let (a, b) = (
                self.y.0.max(1e-9).log10().floor() as i32,
                self.y.1.log10().ceil() as i32,
            );
            (a..=b).map(|e| 10f64.powi(e)).collect()
        } else {
            (0..=4)
                .map(|k| self.y.0 + (self.y.1 - self.y.0) * k as f64 / 4.0)
                .collect()
        };
        for t in ticks {
            let y = self.py(t);
            if y < 15.0 || y > y0 + 1.0 {
                continue;
            }
            let _ = write!(
                s,
                r##"<line x1="{}" y1="{y}" x2="{x0}" y2="{y}" stroke="#333"/><text x="{}" y="{}" text-anchor="end">{}</text>"##,
                x0 - 4.0,
                x0 - 6.0,
                y + 4.0,
                fmt(t)
            );
        }
    }
}

fn fmt(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

/// Grouped bars: `groups` along x (e.g. stages), one bar per series.
pub fn bars(
    title: &str,
    ylabel: &str,
    groups: &[&str],
    series: &[(String, Vec<Option<f64>>)],
    log_y: bool,
) -> String {
    let max = series
        .iter()
        .flat_map(|(_, v)| v.iter().flatten())
        .fold(1e-3f64, |m, &x| m.max(x));
    let min = series
        .iter()
        .flat_map(|(_, v)| v.iter().flatten())
        .fold(max, |m, &x| m.min(x));
    let f = Frame {
        w: 560.0,
        h: 260.0,
        left: 55.0,
        bottom: 40.0,
        x: (0.0, groups.len() as f64),
        y: if log_y {
            (min * 0.5, max * 1.5)
        } else {
            (0.0, max * 1.1)
        },
        log_y,
    };
    let mut s = String::new();
    f.axes(&mut s, title, "stage", ylabel);
    let n = series.len().max(1) as f64;
    for (g, name) in groups.iter().enumerate() {
        let _ = write!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            f.px(g as f64 + 0.5),
            f.h - f.bottom + 14.0,
            esc(name)
        );
        for (k, (_, vals)) in series.iter().enumerate() {
            if let Some(Some(v)) = vals.get(g) {
                let x = f.px(g as f64 + 0.1 + 0.8 * k as f64 / n);
                let w = f.px(0.8 / n) - f.px(0.0) - 1.0;
                let y = f.py(*v);
                let base = f.py(f.y.0);
                let _ = write!(
                    s,
                    r#"<rect x="{x:.1}" y="{y:.1}" width="{w:.1}" height="{:.1}" fill="{}"><title>{}: {v:.4}</title></rect>"#,
                    (base - y).max(0.0),
                    PALETTE[k % 6],
                    esc(&series[k].0)
                );
            }
        }
    }
    legend(&mut s, &f, series.iter().map(|(n, _)| n.as_str()));
    s.push_str("</svg>");
    s
}

fn legend<'a>(s: &mut String, f: &Frame, names: impl Iterator<Item = &'a str>) {
    for (k, n) in names.enumerate() {
        let y = 30.0 + 14.0 * k as f64;
        let x = f.w - 190.0;
        let _ = write!(
            s,
            r#"<rect x="{x}" y="{}" width="10" height="10" fill="{}"/><text x="{}" y="{}">{}</text>"#,
            y - 9.0,
            PALETTE[k % 6],
            x + 14.0,
            y,
            esc(n)
        );
    }
}

/// Lines through (x, y) points.
pub fn lines(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[(String, Vec<(f64, f64)>)],
    log_y: bool,
) -> String {
    let pts = series.iter().flat_map(|(_, v)| v.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let f = Frame {
        w: 560.0,
        h: 260.0,
        left: 55.0,
        bottom: 40.0,
        x: (x0, x1),
        y: if log_y {
            (y0.max(1e-4), y1 * 1.2)
        } else {
            (0.0f64.min(y0), y1 * 1.05)
        },
        log_y,
    };
    let mut s = String::new();
    f.axes(&mut s, title, xlabel, ylabel);
    for k in 0..=4 {
        let x = x0 + (x1 - x0) * k as f64 / 4.0;
        let _ = write!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            f.px(x),
            f.h - f.bottom + 14.0,
            fmt(x)
        );
    }
    for (k, (_, v)) in series.iter().enumerate() {
        let path: Vec<String> = v
            .iter()
            .map(|&(x, y)| format!("{:.1},{:.1}", f.px(x), f.py(y)))
            .collect();
        let _ = write!(
            s,
            r#"<polyline fill="none" stroke="{}" stroke-width="1.5" points="{}"/>"#,
            PALETTE[k % 6],
            path.join(" ")
        );
    }
    legend(&mut s, &f, series.iter().map(|(n, _)| n.as_str()));
    s.push_str("</svg>");
    s
}

/// A labelled set of points: (label, colour index, marker 'o' or 'x', points).
pub type PointSet = (String, usize, char, Vec<(f64, f64)>);

/// Points in a plane with equal axes (a court view): (label, colour index,
/// marker 'o' or 'x', points).
pub fn court(title: &str, xr: (f64, f64), yr: (f64, f64), sets: &[PointSet]) -> String {
    let f = Frame {
        w: 560.0,
        h: 300.0,
        left: 45.0,
        bottom: 35.0,
        x: xr,
        y: yr,
        log_y: false,
    };
    let mut s = String::new();
    f.axes(&mut s, title, "x along the court (m)", "y (m)");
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
    for (label, c, m, pts) in sets {
        for &(x, y) in pts {
            let (px, py) = (f.px(x), f.py(y));
            if *m == 'x' {
                let _ = write!(
                    s,
                    r#"<path d="M{} {}L{} {}M{} {}L{} {}" stroke="{}" stroke-width="1.5"/>"#,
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
        let _ = label;
    }
    legend(&mut s, &f, sets.iter().map(|(l, _, _, _)| l.as_str()));
    s.push_str("</svg>");
    s
}
