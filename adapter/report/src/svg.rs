//! The report's SVG plots, written as text: error per validation pose (two panels, each on
//! its own axis), the panel map, the histogram of errors and the trend. Every plot has a
//! `<title>` and a `<desc>` (named by `aria-labelledby`), units on every axis, and tells
//! its series apart by marker shape and dash as well as by colour; the colours come from
//! the sequential viridis palette, whose lightness grows monotonically, so they stay
//! apart in greyscale print.

use crate::{MapHole, Panel, Trend};
use nalgebra::Vector3;
use reentry_station::advisor::principal_axes;
use std::fmt::Write as _;

/// Viridis at nine stops (dark purple → yellow).
const VIRIDIS: [[f64; 3]; 9] = [
    [68.0, 1.0, 84.0],
    [71.0, 44.0, 122.0],
    [59.0, 81.0, 139.0],
    [44.0, 113.0, 142.0],
    [33.0, 144.0, 141.0],
    [39.0, 173.0, 129.0],
    [92.0, 200.0, 99.0],
    [170.0, 220.0, 50.0],
    [253.0, 231.0, 37.0],
];

/// Series styles: colour (dark, middle, light of viridis), marker, dash.
pub(crate) const INITIAL: Style = Style {
    colour: "#21918c",
    marker: Marker::Circle,
    dash: "6 3",
};
pub(crate) const COMPENSATED: Style = Style {
    colour: "#440154",
    marker: Marker::Square,
    dash: "",
};
pub(crate) const UNCOMPENSATED: Style = Style {
    colour: "#3b528b",
    marker: Marker::Triangle,
    dash: "2 2",
};

/// How a series looks.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Style {
    colour: &'static str,
    marker: Marker,
    dash: &'static str,
}

/// Marker shapes.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Marker {
    Circle,
    Square,
    Triangle,
    Cross,
}

/// One series of values per pose.
pub(crate) struct Series<'a> {
    pub label: &'a str,
    pub values: &'a [f64],
    pub style: Style,
}

/// A horizontal (or, in the histogram, vertical) reference line.
pub(crate) struct Line<'a> {
    pub label: &'a str,
    pub value: f64,
    pub dash: &'static str,
}

/// The colour of `t` in 0..=1 on viridis.
pub(crate) fn viridis(t: f64) -> String {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let c: Vec<u8> = (0..3)
        .map(|k| (VIRIDIS[i][k] + (VIRIDIS[i + 1][k] - VIRIDIS[i][k]) * f).round() as u8)
        .collect();
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// Escape text for XML/HTML content and attribute values (quick-xml's escaper).
pub(crate) fn esc(s: &str) -> String {
    quick_xml::escape::escape(s).into_owned()
}

/// A round tick step near `raw` (1, 2 or 5 × 10^k).
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let k = if m <= 1.0 {
        1.0
    } else if m <= 2.0 {
        2.0
    } else if m <= 5.0 {
        5.0
    } else {
        10.0
    };
    k * p
}

fn fmt_tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    format!("{v:.decimals$}")
}

/// A range from 0 (or `lo`) to a round value above `hi`, with its step.
fn axis_range(lo: f64, hi: f64, ticks: f64) -> (f64, f64, f64) {
    let hi = if hi.is_finite() && hi > lo {
        hi
    } else {
        lo + 1.0
    };
    let step = nice_step((hi - lo) / ticks);
    let lo = (lo / step).floor() * step;
    let hi = (hi / step).ceil() * step;
    (lo, hi, step)
}

/// The drawing area of one plot and its data ranges.
struct Area {
    x: f64,
    y: f64,
    w: f64,
    h: f64,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Area {
    fn sx(&self, v: f64) -> f64 {
        self.x + self.w * (v - self.x0) / (self.x1 - self.x0)
    }
    fn sy(&self, v: f64) -> f64 {
        self.y + self.h * (1.0 - ((v - self.y0) / (self.y1 - self.y0)).clamp(-0.02, 1.02))
    }

    /// Frame, grid, ticks and axis labels.
    fn axes(&self, s: &mut String, x_step: f64, y_step: f64, x_label: &str, y_label: &str) {
        let (x, y, w, h) = (self.x, self.y, self.w, self.h);
        let _ = writeln!(
            s,
            r##"<rect x="{x:.1}" y="{y:.1}" width="{w:.1}" height="{h:.1}" fill="none" stroke="#000"/>"##
        );
        let n = ((self.y1 - self.y0) / y_step).round() as usize;
        for k in 0..=n {
            let v = self.y0 + y_step * k as f64;
            let py = self.sy(v);
            let _ = writeln!(
                s,
                r##"<line x1="{x:.1}" y1="{py:.1}" x2="{:.1}" y2="{py:.1}" stroke="#ccc" stroke-width="0.6"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                x + w,
                x - 5.0,
                py + 4.0,
                fmt_tick(v, y_step)
            );
        }
        let n = ((self.x1 - self.x0) / x_step).round() as usize;
        for k in 0..=n {
            let v = self.x0 + x_step * k as f64;
            let px = self.sx(v);
            let _ = writeln!(
                s,
                r##"<line x1="{px:.1}" y1="{:.1}" x2="{px:.1}" y2="{:.1}" stroke="#000"/><text x="{px:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
                y + h,
                y + h + 4.0,
                y + h + 16.0,
                fmt_tick(v, x_step)
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            x + w / 2.0,
            y + h + 32.0,
            esc(x_label)
        );
        let _ = writeln!(
            s,
            r#"<text transform="translate({:.1} {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
            x - 44.0,
            y + h / 2.0,
            esc(y_label)
        );
    }
}

fn marker(s: &mut String, m: Marker, x: f64, y: f64, fill: &str, stroke: &str) {
    let _ = match m {
        Marker::Circle => writeln!(
            s,
            r#"<circle cx="{x:.1}" cy="{y:.1}" r="3.2" fill="{fill}" stroke="{stroke}"/>"#
        ),
        Marker::Square => writeln!(
            s,
            r#"<rect x="{:.1}" y="{:.1}" width="6" height="6" fill="{fill}" stroke="{stroke}"/>"#,
            x - 3.0,
            y - 3.0
        ),
        Marker::Triangle => writeln!(
            s,
            r#"<path d="M{x:.1} {:.1}L{:.1} {:.1}L{:.1} {:.1}Z" fill="{fill}" stroke="{stroke}"/>"#,
            y - 4.5,
            x + 4.0,
            y + 3.0,
            x - 4.0,
            y + 3.0
        ),
        Marker::Cross => writeln!(
            s,
            r#"<path d="M{:.1} {:.1}L{:.1} {:.1}M{:.1} {:.1}L{:.1} {:.1}" stroke="{stroke}" stroke-width="1.6"/>"#,
            x - 3.5,
            y - 3.5,
            x + 3.5,
            y + 3.5,
            x - 3.5,
            y + 3.5,
            x + 3.5,
            y - 3.5
        ),
    };
}

/// Opening tag with title and description.
fn open(s: &mut String, id: &str, w: f64, h: f64, title: &str, desc: &str) {
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" id="{id}" class="plot" viewBox="0 0 {w} {h}" role="img" aria-labelledby="{id}-title {id}-desc" font-family="sans-serif" font-size="11">"#
    );
    let _ = writeln!(
        s,
        r#"<title id="{id}-title">{}</title><desc id="{id}-desc">{}</desc>"#,
        esc(title),
        esc(desc)
    );
    let _ = writeln!(s, r##"<rect width="{w}" height="{h}" fill="#fff"/>"##);
}

fn legend(s: &mut String, x: f64, y: f64, items: &[(&str, Style)]) {
    for (k, (label, st)) in items.iter().enumerate() {
        let yy = y + 15.0 * k as f64;
        let _ = writeln!(
            s,
            r#"<line x1="{x:.1}" y1="{yy:.1}" x2="{:.1}" y2="{yy:.1}" stroke="{}" stroke-width="1.5" stroke-dasharray="{}"/>"#,
            x + 24.0,
            st.colour,
            st.dash
        );
        marker(s, st.marker, x + 12.0, yy, st.colour, st.colour);
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
            x + 30.0,
            yy + 4.0,
            esc(label)
        );
    }
}

const POSE: &str = "validation pose (number)";

/// One panel of values per pose with reference lines.
fn pose_panel(
    s: &mut String,
    area_y: f64,
    h: f64,
    series: &[Series<'_>],
    lines: &[Line<'_>],
    labels: (&str, &str),
) {
    let (x_label, y_label) = labels;
    let n = series
        .iter()
        .map(|x| x.values.len())
        .max()
        .unwrap_or(1)
        .max(1);
    let hi = series
        .iter()
        .flat_map(|x| x.values.iter())
        .chain(lines.iter().map(|l| &l.value))
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0_f64, f64::max);
    let (y0, y1, ys) = axis_range(0.0, hi * 1.05, 5.0);
    let (x0, x1, xs) = axis_range(0.0, n as f64, 10.0);
    let a = Area {
        x: 62.0,
        y: area_y,
        w: 620.0,
        h,
        x0,
        x1,
        y0,
        y1,
    };
    a.axes(s, xs, ys, x_label, y_label);
    for l in lines {
        let y = a.sy(l.value);
        let _ = writeln!(
            s,
            r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#000" stroke-width="1" stroke-dasharray="{}"/><text x="{:.1}" y="{:.1}" text-anchor="end" font-size="10">{}</text>"##,
            a.x,
            a.x + a.w,
            l.dash,
            a.x + a.w - 4.0,
            y - 3.0,
            esc(l.label)
        );
    }
    for sr in series {
        let pts: Vec<String> = sr
            .values
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .map(|(i, v)| format!("{:.1},{:.1}", a.sx(i as f64 + 1.0), a.sy(*v)))
            .collect();
        let _ = writeln!(
            s,
            r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="1.4" stroke-dasharray="{}"/>"#,
            pts.join(" "),
            sr.style.colour,
            sr.style.dash
        );
        for (i, v) in sr.values.iter().enumerate().filter(|(_, v)| v.is_finite()) {
            marker(
                s,
                sr.style.marker,
                a.sx(i as f64 + 1.0),
                a.sy(*v),
                sr.style.colour,
                sr.style.colour,
            );
        }
    }
}

/// Error per validation pose: the uncompensated errors (if any) in the upper panel, the
/// initial and compensated ones in the lower, each panel on its own axis.
pub(crate) fn pose_plot(
    upper: Option<Series<'_>>,
    lower: &[Series<'_>],
    lines_upper: &[Line<'_>],
    lines_lower: &[Line<'_>],
    desc: &str,
) -> String {
    let (w, ph) = (700.0, 170.0);
    let h = if upper.is_some() {
        2.0 * ph + 150.0
    } else {
        ph + 100.0
    };
    let mut s = String::new();
    open(
        &mut s,
        "plot-poses",
        w,
        h,
        "Error per validation pose",
        desc,
    );
    let mut y = 14.0;
    let mut items: Vec<(&str, Style)> = vec![];
    if let Some(u) = &upper {
        pose_panel(
            &mut s,
            y,
            ph,
            std::slice::from_ref(u),
            lines_upper,
            (POSE, "before compensation (mm)"),
        );
        items.push((u.label, u.style));
        y += ph + 50.0;
    }
    pose_panel(&mut s, y, ph, lower, lines_lower, (POSE, "error (mm)"));
    items.extend(lower.iter().map(|x| (x.label, x.style)));
    legend(&mut s, 70.0, y + ph + 50.0, &items);
    s.push_str("</svg>\n");
    s
}

/// Histogram of errors: side-by-side bars per bin for each series, a vertical line at
/// the tolerance.
pub(crate) fn histogram(series: &[Series<'_>], tolerance_mm: f64, desc: &str) -> String {
    let (w, h) = (700.0, 290.0);
    let mut s = String::new();
    open(
        &mut s,
        "plot-histogram",
        w,
        h,
        "Histogram of validation errors",
        desc,
    );
    let hi = series
        .iter()
        .flat_map(|x| x.values.iter())
        .copied()
        .chain([tolerance_mm])
        .filter(|v| v.is_finite())
        .fold(0.0_f64, f64::max);
    let (x0, x1, xs) = axis_range(0.0, hi * 1.02, 10.0);
    let bin = xs / 2.0;
    let nbins = ((x1 - x0) / bin).round().max(1.0) as usize;
    let counts: Vec<Vec<usize>> = series
        .iter()
        .map(|sr| {
            let mut c = vec![0; nbins];
            for v in sr.values.iter().filter(|v| v.is_finite()) {
                let k = (((v - x0) / bin).floor().max(0.0) as usize).min(nbins - 1);
                c[k] += 1;
            }
            c
        })
        .collect();
    let top = counts.iter().flatten().copied().max().unwrap_or(1).max(1);
    let (y0, y1, ys) = axis_range(0.0, top as f64, 5.0);
    let ys = ys.max(1.0);
    let a = Area {
        x: 62.0,
        y: 14.0,
        w: 620.0,
        h: 190.0,
        x0,
        x1,
        y0,
        y1: y1.max(ys),
    };
    a.axes(&mut s, xs, ys, "error (mm)", "validation poses (count)");
    let k = series.len().max(1) as f64;
    let bw = (a.sx(bin) - a.sx(0.0)) / k;
    for (j, (sr, c)) in series.iter().zip(&counts).enumerate() {
        for (b, &n) in c.iter().enumerate().filter(|(_, n)| **n > 0) {
            let x = a.sx(x0 + bin * b as f64) + bw * j as f64;
            let y = a.sy(n as f64);
            let _ = writeln!(
                s,
                r##"<rect x="{x:.1}" y="{y:.1}" width="{:.1}" height="{:.1}" fill="{}" stroke="#000" stroke-width="0.5"><title>{}: {n} between {:.3} and {:.3} mm</title></rect>"##,
                bw,
                a.y + a.h - y,
                sr.style.colour,
                esc(sr.label),
                x0 + bin * b as f64,
                x0 + bin * (b + 1) as f64
            );
        }
    }
    let tx = a.sx(tolerance_mm);
    let _ = writeln!(
        s,
        r##"<line x1="{tx:.1}" y1="{:.1}" x2="{tx:.1}" y2="{:.1}" stroke="#000" stroke-width="1.5" stroke-dasharray="5 3"/><text x="{:.1}" y="{:.1}" font-size="10">tolerance {tolerance_mm:.3} mm</text>"##,
        a.y,
        a.y + a.h,
        tx + 3.0,
        a.y + 12.0
    );
    let items: Vec<(&str, Style)> = series.iter().map(|x| (x.label, x.style)).collect();
    for (k, (label, st)) in items.iter().enumerate() {
        let yy = a.y + a.h + 50.0 + 15.0 * k as f64;
        let _ = writeln!(
            s,
            r##"<rect x="70" y="{:.1}" width="16" height="10" fill="{}" stroke="#000" stroke-width="0.5"/><text x="92" y="{:.1}">{}</text>"##,
            yy - 6.0,
            st.colour,
            yy + 4.0,
            esc(label)
        );
    }
    s.push_str("</svg>\n");
    s
}

/// The panel map: work holes in the panel's two principal directions, filled by their
/// predicted 95 % error (viridis, light = small, with a colour bar in mm), reference holes
/// as labelled open triangles, validation poses as crosses.
pub(crate) fn panel_map(panel: &Panel, desc: &str) -> String {
    let (w, h) = (700.0, 470.0);
    let mut s = String::new();
    open(
        &mut s,
        "plot-map",
        w,
        h,
        "Map of the panel: predicted 95 % error per work hole",
        desc,
    );
    let Some(frame) = MapFrame::of(panel) else {
        let _ = writeln!(
            s,
            r#"<text x="20" y="40">too few holes to draw a map</text></svg>"#
        );
        return s;
    };
    let (area, us) = map_area(panel, &frame);
    area.axes(
        &mut s,
        us,
        us,
        "panel, first principal direction (mm)",
        "second principal direction (mm)",
    );
    let map = MapView { frame, area };
    let (lo, hi) = predicted_range(panel);
    map_work_holes(&mut s, panel, &map, lo, hi);
    for m in &panel.validation {
        let (x, y) = map.at(m);
        marker(&mut s, Marker::Cross, x, y, "none", "#000");
    }
    map_reference_holes(&mut s, panel, &map);
    map_colour_bar(&mut s, &map.area, lo, hi);
    map_legend(&mut s, &map.area);
    s.push_str("</svg>\n");
    s
}

/// The panel's plane: the centroid and the two principal directions of its holes.
struct MapFrame {
    c: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
}

impl MapFrame {
    /// The frame of the work holes, or of all holes with fewer than three work holes;
    /// `None` with fewer than three holes in all.
    fn of(panel: &Panel) -> Option<MapFrame> {
        let work: Vec<Vector3<f64>> = panel.work.iter().map(hole_point).collect();
        let basis: Vec<Vector3<f64>> = if work.len() >= 3 {
            work
        } else {
            all_holes(panel).map(hole_point).collect()
        };
        if basis.len() < 3 {
            return None;
        }
        let (c, u, v) = principal_axes(&basis);
        Some(MapFrame { c, u, v })
    }

    /// A hole in the panel's two principal directions (mm).
    fn proj(&self, m: &MapHole) -> (f64, f64) {
        let x = hole_point(m);
        ((x - self.c).dot(&self.u), (x - self.c).dot(&self.v))
    }
}

/// The map's frame and its drawing area.
struct MapView {
    frame: MapFrame,
    area: Area,
}

impl MapView {
    /// Where a hole lands on the drawing.
    fn at(&self, m: &MapHole) -> (f64, f64) {
        let (pu, pv) = self.frame.proj(m);
        (self.area.sx(pu), self.area.sy(pv))
    }
}

/// A hole's nominal position as a vector.
fn hole_point(m: &MapHole) -> Vector3<f64> {
    Vector3::from(m.p)
}

/// Work, reference and validation holes, in that order.
fn all_holes(panel: &Panel) -> impl Iterator<Item = &MapHole> {
    panel
        .work
        .iter()
        .chain(&panel.reference)
        .chain(&panel.validation)
}

/// The map's drawing area, at equal scale on both axes and aligned to the tick step,
/// with that step.
fn map_area(panel: &Panel, frame: &MapFrame) -> (Area, f64) {
    let all: Vec<(f64, f64)> = all_holes(panel).map(|m| frame.proj(m)).collect();
    let (umin, umax) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.0), b.max(p.0))
        });
    let (vmin, vmax) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.1), b.max(p.1))
        });
    let (u0, u1, us) = axis_range(umin, umax, 8.0);
    let (v0, v1, _) = axis_range(vmin, vmax, 5.0);
    // Equal scale on both axes: widen the narrower range.
    let (pw, ph) = (520.0, 330.0);
    let scale = (pw / (u1 - u0)).min(ph / (v1 - v0));
    let (du, dv) = (pw / scale - (u1 - u0), ph / scale - (v1 - v0));
    let a = Area {
        x: 70.0,
        y: 14.0,
        w: pw,
        h: ph,
        x0: u0 - du / 2.0,
        x1: u1 + du / 2.0,
        y0: v0 - dv / 2.0,
        y1: v1 + dv / 2.0,
    };
    let a = Area {
        x0: (a.x0 / us).floor() * us,
        x1: (a.x0 / us).floor() * us + pw / scale,
        y0: (a.y0 / us).floor() * us,
        y1: (a.y0 / us).floor() * us + ph / scale,
        ..a
    };
    (a, us)
}

/// The smallest and largest finite predicted 95 % error of the work holes (infinite
/// without one).
fn predicted_range(panel: &Panel) -> (f64, f64) {
    let vals: Vec<f64> = panel
        .work
        .iter()
        .filter_map(|m| m.predicted_95_mm)
        .filter(|v| v.is_finite())
        .collect();
    let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (lo, hi)
}

/// The work holes as circles filled by their predicted 95 % error, grey without one.
fn map_work_holes(s: &mut String, panel: &Panel, map: &MapView, lo: f64, hi: f64) {
    let t = |x: f64| if hi > lo { (x - lo) / (hi - lo) } else { 0.5 };
    for m in &panel.work {
        let (cx, cy) = map.at(m);
        let (fill, tip) = match m.predicted_95_mm {
            Some(x) if x.is_finite() => (
                viridis(1.0 - t(x)),
                format!("{}: predicted 95 % error {x:.4} mm", m.name),
            ),
            _ => ("#bbbbbb".to_string(), format!("{}: no prediction", m.name)),
        };
        let _ = writeln!(
            s,
            r##"<circle cx="{cx:.1}" cy="{cy:.1}" r="4" fill="{fill}" stroke="#333" stroke-width="0.5"><title>{}</title></circle>"##,
            esc(&tip)
        );
    }
}

/// The reference holes as labelled open triangles.
fn map_reference_holes(s: &mut String, panel: &Panel, map: &MapView) {
    for m in &panel.reference {
        let (x, y) = map.at(m);
        let _ = writeln!(
            s,
            r##"<path d="M{x:.1} {:.1}L{:.1} {:.1}L{:.1} {:.1}Z" fill="none" stroke="#000" stroke-width="1.8"/><text x="{:.1}" y="{:.1}" font-size="10">{}</text>"##,
            y - 8.0,
            x + 7.0,
            y + 5.0,
            x - 7.0,
            y + 5.0,
            x + 8.0,
            y - 6.0,
            esc(&m.name)
        );
    }
}

/// The colour bar from `lo` to `hi` mm right of the map (none without a prediction).
fn map_colour_bar(s: &mut String, a: &Area, lo: f64, hi: f64) {
    let (bx, top, bottom) = (a.x + a.w + 40.0, a.y + 10.0, a.y + a.h - 10.0);
    if !hi.is_finite() {
        return;
    }
    for i in 0..32 {
        let f0 = i as f64 / 32.0;
        let y = bottom - (bottom - top) * (f0 + 1.0 / 32.0);
        let _ = writeln!(
            s,
            r#"<rect x="{bx:.1}" y="{y:.1}" width="16" height="{:.2}" fill="{}"/>"#,
            (bottom - top) / 32.0 + 0.4,
            viridis(1.0 - (f0 + 1.0 / 64.0))
        );
    }
    let _ = writeln!(
        s,
        r##"<rect x="{bx:.1}" y="{top:.1}" width="16" height="{:.1}" fill="none" stroke="#000" stroke-width="0.5"/><text x="{:.1}" y="{:.1}">{hi:.3}</text><text x="{:.1}" y="{:.1}">{lo:.3}</text><text transform="translate({:.1} {:.1}) rotate(-90)" text-anchor="middle">predicted 95 % error (mm)</text>"##,
        bottom - top,
        bx + 20.0,
        top + 4.0,
        bx + 20.0,
        bottom + 4.0,
        bx + 66.0,
        (top + bottom) / 2.0
    );
}

/// The map's legend below the drawing: work hole, reference hole, validation pose.
fn map_legend(s: &mut String, a: &Area) {
    let ly = a.y + a.h + 56.0;
    let _ = writeln!(
        s,
        r##"<circle cx="80" cy="{ly:.1}" r="4" fill="{}" stroke="#333" stroke-width="0.5"/><text x="92" y="{:.1}">work hole (fill: predicted 95 % error)</text>"##,
        viridis(0.5),
        ly + 4.0
    );
    let _ = writeln!(
        s,
        r##"<path d="M320 {:.1}L327 {:.1}L313 {:.1}Z" fill="none" stroke="#000" stroke-width="1.8"/><text x="334" y="{:.1}">reference hole</text>"##,
        ly - 8.0,
        ly + 5.0,
        ly + 5.0,
        ly + 4.0
    );
    marker(s, Marker::Cross, 460.0, ly, "none", "#000");
    let _ = writeln!(
        s,
        r#"<text x="470" y="{:.1}">validation pose</text>"#,
        ly + 4.0
    );
}

/// The trend: predicted 95 % error and measured max per earlier run, against their
/// order, with the tolerance.
pub(crate) fn trend_plot(trend: &Trend, tolerance_mm: f64) -> String {
    let pred: Vec<f64> = trend
        .points
        .iter()
        .map(|p| p.predicted_95_mm.unwrap_or(f64::NAN))
        .collect();
    let meas: Vec<f64> = trend
        .points
        .iter()
        .map(|p| p.measured_max_mm.unwrap_or(f64::NAN))
        .collect();
    let series = [
        Series {
            label: "predicted 95 % error, worst work hole",
            values: &pred,
            style: UNCOMPENSATED,
        },
        Series {
            label: "measured max (eq. 22/23)",
            values: &meas,
            style: COMPENSATED,
        },
    ];
    let lines = [Line {
        label: "tolerance",
        value: tolerance_mm,
        dash: "5 3",
    }];
    let mut s = String::new();
    let desc = format!(
        "{} earlier runs of the station, oldest first",
        trend.points.len()
    );
    open(
        &mut s,
        "plot-trend",
        700.0,
        270.0,
        "Trend of the station",
        &desc,
    );
    pose_panel(
        &mut s,
        14.0,
        170.0,
        &series,
        &lines,
        ("run (number, oldest first)", "error (mm)"),
    );
    let items: Vec<(&str, Style)> = series.iter().map(|x| (x.label, x.style)).collect();
    legend(&mut s, 70.0, 240.0, &items);
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_ends_and_lightness_grows() {
        assert_eq!(viridis(0.0), "#440154");
        assert_eq!(viridis(1.0), "#fde725");
        let lum = |c: &str| {
            let v = |i: usize| u8::from_str_radix(&c[i..i + 2], 16).map_or(0.0, f64::from);
            0.2126 * v(1) + 0.7152 * v(3) + 0.0722 * v(5)
        };
        let mut last = -1.0;
        for i in 0..=20 {
            let l = lum(&viridis(i as f64 / 20.0));
            assert!(l > last, "greyscale order breaks at {i}");
            last = l;
        }
    }

    #[test]
    fn nice_steps() {
        assert_eq!(nice_step(0.07), 0.1);
        assert_eq!(nice_step(0.3), 0.5);
        assert_eq!(nice_step(1.5), 2.0);
        assert_eq!(axis_range(0.0, 0.43, 5.0), (0.0, 0.5, 0.1));
    }
}
