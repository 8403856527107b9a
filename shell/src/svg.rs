//! Small line plots written as SVG (linear or logarithmic axes, optional error bars), for reports
//! that must open anywhere without a plotting stack.

use std::fmt::Write as _;

/// One named series of (x, y) points (positive ones only on a logarithmic axis).
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// One named series of (x, y, error of y) points, drawn with error bars.
pub struct ErrorSeries {
    pub name: String,
    pub points: Vec<(f64, f64, f64)>,
}

const COLORS: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2",
];

/// How one axis maps values.
#[derive(Clone, Copy, PartialEq)]
enum Scale {
    Linear,
    Log,
}

/// Axis range and tick values (in data units).
struct Axis {
    scale: Scale,
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
}

impl Axis {
    fn new(scale: Scale, values: impl Iterator<Item = f64>) -> Axis {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values.filter(|v| v.is_finite() && (scale == Scale::Linear || *v > 0.0)) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if !lo.is_finite() {
            (lo, hi) = if scale == Scale::Log {
                (0.1, 10.0)
            } else {
                (0.0, 1.0)
            };
        }
        match scale {
            Scale::Log => {
                let (mut a, mut b) = (lo.log10().floor(), hi.log10().ceil());
                if a == b {
                    (a, b) = (a - 1.0, b + 1.0);
                }
                Axis {
                    scale,
                    lo: 10f64.powf(a),
                    hi: 10f64.powf(b),
                    ticks: (a as i32..=b as i32).map(|d| 10f64.powi(d)).collect(),
                }
            }
            Scale::Linear => {
                if lo == hi {
                    let pad = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
                    (lo, hi) = (lo - pad, hi + pad);
                }
                // About six ticks at 1, 2 or 5 times a power of ten.
                let raw = (hi - lo) / 6.0;
                let mag = 10f64.powf(raw.log10().floor());
                let step = [1.0, 2.0, 5.0, 10.0]
                    .iter()
                    .map(|m| m * mag)
                    .find(|s| *s >= raw)
                    .unwrap_or(10.0 * mag);
                let (a, b) = ((lo / step).floor() * step, (hi / step).ceil() * step);
                let count = ((b - a) / step).round() as usize;
                Axis {
                    scale,
                    lo: a,
                    hi: b,
                    ticks: (0..=count).map(|k| a + k as f64 * step).collect(),
                }
            }
        }
    }

    /// Position in [0, 1] along the axis.
    fn frac(&self, v: f64) -> f64 {
        match self.scale {
            Scale::Linear => (v - self.lo) / (self.hi - self.lo),
            Scale::Log => (v.log10() - self.lo.log10()) / (self.hi.log10() - self.lo.log10()),
        }
    }

    fn label(&self, v: f64) -> String {
        match self.scale {
            Scale::Log => format!("1e{}", v.log10().round() as i32),
            Scale::Linear => {
                let s = format!("{v:.6}");
                let s = s.trim_end_matches('0').trim_end_matches('.');
                if s == "-0" {
                    "0".into()
                } else {
                    s.into()
                }
            }
        }
    }

    fn shows(&self, v: f64) -> bool {
        v.is_finite() && (self.scale == Scale::Linear || v > 0.0)
    }
}

fn draw(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    scales: (Scale, Scale),
    series: &[ErrorSeries],
) -> String {
    let (w, h, left, right, top, bottom) = (720.0, 480.0, 80.0, 190.0, 40.0, 60.0);
    let all = || series.iter().flat_map(|s| s.points.iter().copied());
    let xa = Axis::new(scales.0, all().map(|p| p.0));
    let ya = Axis::new(
        scales.1,
        all().flat_map(|p| {
            let e = if p.2.is_finite() { p.2 } else { 0.0 };
            [p.1 - e, p.1 + e, p.1]
        }),
    );
    let px = |x: f64| left + xa.frac(x) * (w - left - right);
    let py = |y: f64| h - bottom - ya.frac(y) * (h - top - bottom);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="24" font-size="15" text-anchor="middle">{title}</text>"#,
        (left + w - right) / 2.0
    );
    for &t in &xa.ticks {
        let x = px(t);
        let _ = writeln!(
            s,
            r##"<line x1="{x:.1}" y1="{top}" x2="{x:.1}" y2="{}" stroke="#ddd"/><text x="{x:.1}" y="{}" text-anchor="middle">{}</text>"##,
            h - bottom,
            h - bottom + 18.0,
            xa.label(t)
        );
    }
    for &t in &ya.ticks {
        let y = py(t);
        let _ = writeln!(
            s,
            r##"<line x1="{left}" y1="{y:.1}" x2="{}" y2="{y:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##,
            w - right,
            left - 6.0,
            y + 4.0,
            ya.label(t)
        );
    }
    let _ = writeln!(
        s,
        r#"<rect x="{left}" y="{top}" width="{}" height="{}" fill="none" stroke="black"/>"#,
        w - left - right,
        h - top - bottom
    );
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">{xlabel}</text>"#,
        (left + w - right) / 2.0,
        h - 16.0
    );
    let _ = writeln!(
        s,
        r#"<text x="18" y="{}" text-anchor="middle" transform="rotate(-90 18 {})">{ylabel}</text>"#,
        (top + h - bottom) / 2.0,
        (top + h - bottom) / 2.0
    );
    for (k, ser) in series.iter().enumerate() {
        let c = COLORS[k % COLORS.len()];
        let shown: Vec<(f64, f64, f64)> = ser
            .points
            .iter()
            .copied()
            .filter(|p| xa.shows(p.0) && ya.shows(p.1))
            .collect();
        let path: Vec<String> = shown
            .iter()
            .map(|&(x, y, _)| format!("{:.1},{:.1}", px(x), py(y)))
            .collect();
        if !path.is_empty() {
            let _ = writeln!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="1.5"/>"#,
                path.join(" ")
            );
        }
        for &(x, y, e) in &shown {
            if e.is_finite() && e > 0.0 {
                let (lo, hi) = (y - e, y + e);
                let lo = if ya.shows(lo) { lo } else { ya.lo };
                let _ = writeln!(
                    s,
                    r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{c}"/>"#,
                    px(x),
                    py(lo),
                    px(x),
                    py(hi)
                );
            }
            let _ = writeln!(
                s,
                r#"<circle cx="{:.1}" cy="{:.1}" r="3.5" fill="{c}"/>"#,
                px(x),
                py(y)
            );
        }
        let ly = top + 16.0 + 18.0 * k as f64;
        let _ = writeln!(
            s,
            r#"<circle cx="{}" cy="{}" r="4" fill="{c}"/><text x="{}" y="{}">{}</text>"#,
            w - right + 16.0,
            ly - 4.0,
            w - right + 26.0,
            ly,
            ser.name
        );
    }
    s.push_str("</svg>\n");
    s
}

fn without_errors(series: &[Series]) -> Vec<ErrorSeries> {
    series
        .iter()
        .map(|s| ErrorSeries {
            name: s.name.clone(),
            points: s.points.iter().map(|&(x, y)| (x, y, f64::NAN)).collect(),
        })
        .collect()
}

/// A log-log plot with decade grid lines, markers, lines and a legend.
pub fn loglog(title: &str, xlabel: &str, ylabel: &str, series: &[Series]) -> String {
    draw(
        title,
        xlabel,
        ylabel,
        (Scale::Log, Scale::Log),
        &without_errors(series),
    )
}

/// A plot with linear axes and error bars.
pub fn linear(title: &str, xlabel: &str, ylabel: &str, series: &[ErrorSeries]) -> String {
    draw(
        title,
        xlabel,
        ylabel,
        (Scale::Linear, Scale::Linear),
        series,
    )
}

/// A plot with linear x and logarithmic y, with error bars (distributions, spectra).
pub fn semilog_y(title: &str, xlabel: &str, ylabel: &str, series: &[ErrorSeries]) -> String {
    draw(title, xlabel, ylabel, (Scale::Linear, Scale::Log), series)
}

/// A log-log plot with error bars.
pub fn loglog_errors(title: &str, xlabel: &str, ylabel: &str, series: &[ErrorSeries]) -> String {
    draw(title, xlabel, ylabel, (Scale::Log, Scale::Log), series)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_ticks_cover_the_data_at_round_steps() {
        let a = Axis::new(Scale::Linear, [0.81, 0.95].into_iter());
        assert!(a.lo <= 0.81 && a.hi >= 0.95);
        assert!(a.ticks.len() >= 4 && a.ticks.len() <= 13, "{:?}", a.ticks);
        assert_eq!(a.label(0.8200000000000001), "0.82");
    }

    #[test]
    fn every_point_and_error_bar_is_drawn() {
        let svg = linear(
            "t",
            "x",
            "y",
            &[ErrorSeries {
                name: "a".into(),
                points: vec![(0.0, 1.0, 0.1), (1.0, 2.0, 0.2), (2.0, 1.5, f64::NAN)],
            }],
        );
        assert_eq!(svg.matches("<circle").count(), 3 + 1);
        assert_eq!(svg.matches("stroke=\"#1f77b4\"/>").count(), 2);
    }
}
