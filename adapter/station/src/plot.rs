//! Hand-written SVG line plots of errors per validation pose (like the paper's Fig. 3 and
//! Fig. 5): one polyline with markers per series, optional dashed reference lines (e.g.
//! the paper's figures), axes with round ticks, a legend.
//!
//! This module only produces SVG text; writing it is the caller's job. No plotting crate:
//! the output is small, deterministic and viewable in any browser.

use std::fmt::Write as _;

/// One data series: the value at pose 1, 2, ….
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Values (mm), one per pose.
    pub values: Vec<f64>,
    /// Stroke colour (any SVG colour, e.g. `#1f77b4`).
    pub colour: String,
}

/// A horizontal reference line.
#[derive(Debug, Clone, PartialEq)]
pub struct RefLine {
    /// Legend text.
    pub label: String,
    /// Height (mm).
    pub value: f64,
    /// Stroke colour.
    pub colour: String,
}

/// A line plot of values per pose.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plot {
    /// Title above the plot.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// The data.
    pub series: Vec<Series>,
    /// Reference lines.
    pub lines: Vec<RefLine>,
}

const W: f64 = 760.0;
const H: f64 = 400.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 100.0;

/// A colour palette for series (matplotlib's first four).
pub const PALETTE: [&str; 4] = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e"];

impl Plot {
    /// The plot as a standalone SVG document.
    pub fn to_svg(&self) -> String {
        let sc = self.scale();
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(s, r#"<rect width="{W}" height="{H}" fill="white"/>"#);
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="22" text-anchor="middle" font-size="15">{}</text>"#,
            W / 2.0,
            esc(&self.title)
        );
        sc.ticks(&mut s);
        self.frame(&mut s, &sc);
        self.data(&mut s, &sc);
        self.legend(&mut s, &sc);
        s.push_str("</svg>\n");
        s
    }

    /// The scale: poses across, 0 to the first round tick above every value and line up.
    fn scale(&self) -> Scale {
        let n = self
            .series
            .iter()
            .map(|s| s.values.len())
            .max()
            .unwrap_or(0);
        let finite = |v: &&f64| v.is_finite();
        let ymax_data = self
            .series
            .iter()
            .flat_map(|s| s.values.iter().filter(finite))
            .chain(self.lines.iter().map(|l| &l.value).filter(finite))
            .fold(0.0_f64, |a, &b| a.max(b));
        let step = nice_step(if ymax_data > 0.0 { ymax_data } else { 1.0 } / 5.0);
        let ymax = (ymax_data / step).ceil().max(1.0) * step;
        Scale {
            n,
            ymax,
            step,
            pw: W - LEFT - RIGHT,
            ph: H - TOP - BOTTOM,
        }
    }

    /// The plot's frame and its two axis labels.
    fn frame(&self, s: &mut String, sc: &Scale) {
        let (pw, ph) = (sc.pw, sc.ph);
        let _ = writeln!(
            s,
            r##"<rect x="{LEFT}" y="{TOP}" width="{pw:.1}" height="{ph:.1}" fill="none" stroke="#000"/>"##
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            LEFT + pw / 2.0,
            TOP + ph + 36.0,
            esc(&self.x_label)
        );
        let _ = writeln!(
            s,
            r#"<text x="18" y="{:.1}" text-anchor="middle" transform="rotate(-90 18 {:.1})">{}</text>"#,
            TOP + ph / 2.0,
            TOP + ph / 2.0,
            esc(&self.y_label)
        );
    }

    /// The dashed reference lines, then each series as a polyline with a marker per
    /// finite value.
    fn data(&self, s: &mut String, sc: &Scale) {
        for l in &self.lines {
            let y = sc.ys(l.value);
            let _ = writeln!(
                s,
                r#"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="{}" stroke-dasharray="6 4"/>"#,
                LEFT + sc.pw,
                esc(&l.colour)
            );
        }
        for ser in &self.series {
            let pts: Vec<(f64, f64)> = ser
                .values
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite())
                .map(|(i, v)| (sc.xs(i), sc.ys(*v)))
                .collect();
            let c = esc(&ser.colour);
            let line: Vec<String> = pts.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
            let _ = writeln!(
                s,
                r#"<polyline fill="none" stroke="{c}" stroke-width="1.5" points="{}"/>"#,
                line.join(" ")
            );
            for (x, y) in &pts {
                let _ = writeln!(s, r#"<circle cx="{x:.1}" cy="{y:.1}" r="2.5" fill="{c}"/>"#);
            }
        }
    }

    /// The legend below the x label, two entries per row: series, then reference lines.
    fn legend(&self, s: &mut String, sc: &Scale) {
        let (pw, ph) = (sc.pw, sc.ph);
        let entries = self
            .series
            .iter()
            .map(|x| (&x.label, &x.colour, false))
            .chain(self.lines.iter().map(|l| (&l.label, &l.colour, true)));
        for (i, (label, colour, dashed)) in entries.enumerate() {
            let lx = LEFT + (pw / 2.0) * (i % 2) as f64;
            let ly = TOP + ph + 56.0 + 16.0 * (i / 2) as f64;
            let dash = if dashed {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            };
            let _ = writeln!(
                s,
                r#"<line x1="{lx:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{}" stroke-width="2"{dash}/><text x="{:.1}" y="{:.1}">{}</text>"#,
                lx + 24.0,
                esc(colour),
                lx + 30.0,
                ly + 4.0,
                esc(label)
            );
        }
    }
}

/// Where poses and values land: `n` poses across, 0..`ymax` mm up in ticks of `step`,
/// on a plotting area `pw` × `ph` wide.
struct Scale {
    n: usize,
    ymax: f64,
    step: f64,
    pw: f64,
    ph: f64,
}

impl Scale {
    /// The x of pose `i` (0-based); a single pose sits in the middle.
    fn xs(&self, i: usize) -> f64 {
        if self.n <= 1 {
            LEFT + self.pw / 2.0
        } else {
            LEFT + self.pw * i as f64 / (self.n - 1) as f64
        }
    }

    /// The y of value `v`, clamped to the plot.
    fn ys(&self, v: f64) -> f64 {
        TOP + self.ph * (1.0 - (v / self.ymax).clamp(0.0, 1.0))
    }

    /// The grid with the y ticks, then about ten labelled poses on the x axis.
    fn ticks(&self, s: &mut String) {
        let (n, pw, ph, step) = (self.n, self.pw, self.ph, self.step);
        let ticks = (self.ymax / step).round() as usize;
        for k in 0..=ticks {
            let v = step * k as f64;
            let y = self.ys(v);
            let _ = writeln!(
                s,
                r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                LEFT + pw,
                LEFT - 6.0,
                y + 4.0,
                fmt_tick(v, step)
            );
        }
        if n > 0 {
            let every = n.div_ceil(10).max(1);
            for i in (0..n).filter(|i| i % every == 0 || *i == n - 1) {
                let x = self.xs(i);
                let _ = writeln!(
                    s,
                    r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#000"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
                    TOP + ph,
                    TOP + ph + 5.0,
                    TOP + ph + 18.0,
                    i + 1
                );
            }
        }
    }
}

/// The step of round ticks (1, 2 or 5 × 10^k) nearest above `raw`.
fn nice_step(raw: f64) -> f64 {
    let raw = if raw.is_finite() && raw > 0.0 {
        raw
    } else {
        1.0
    };
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    let m = if f <= 1.0 {
        1.0
    } else if f <= 2.0 {
        2.0
    } else if f <= 5.0 {
        5.0
    } else {
        10.0
    };
    m * mag
}

fn fmt_tick(v: f64, step: f64) -> String {
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    format!("{v:.decimals$}")
}

/// The text escaped for SVG/XML content and attribute values (quick-xml's escaper).
pub(crate) fn esc(s: &str) -> String {
    quick_xml::escape::escape(s).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps() {
        assert_eq!(nice_step(0.08), 0.1);
        assert_eq!(nice_step(0.3), 0.5);
        assert_eq!(nice_step(1.2), 2.0);
        assert_eq!(nice_step(7.0), 10.0);
        assert_eq!(fmt_tick(0.2, 0.1), "0.2");
        assert_eq!(fmt_tick(2.0, 0.5), "2.0");
    }

    #[test]
    fn svg_has_one_marker_per_value_and_escapes_text() {
        let p = Plot {
            title: "errors <before> & after".into(),
            x_label: "pose".into(),
            y_label: "error (mm)".into(),
            series: vec![
                Series {
                    label: "before".into(),
                    values: vec![1.0, 2.4, 0.5],
                    colour: PALETTE[1].into(),
                },
                Series {
                    label: "after".into(),
                    values: vec![0.3, 0.4, f64::NAN],
                    colour: PALETTE[0].into(),
                },
            ],
            lines: vec![RefLine {
                label: "paper max".into(),
                value: 2.4154,
                colour: "#888".into(),
            }],
        };
        let svg = p.to_svg();
        assert!(svg.starts_with("<svg"));
        assert!(svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<circle").count(), 5, "NaN is skipped");
        assert!(svg.contains("errors &lt;before&gt; &amp; after"));
        assert!(!svg.contains("NaN"));
        // The y axis reaches the first tick above the largest value: 2.4154 → 2.5
        // (step 0.5).
        assert!(svg.contains(">2.5</text>"));
        assert!(!svg.contains(">3.0</text>"));
    }
}
