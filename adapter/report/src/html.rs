//! The page: four A4 sheets (summary and verdict · plots · panel map and trend ·
//! provenance), each a `<section class="sheet">` that starts a new printed page. Key
//! figures carry `data-figure` attributes so a test can find them in the DOM.

use crate::svg::{self, COMPENSATED, INITIAL, Line, Series, UNCOMPENSATED, esc};
use crate::{ReportInput, Trend, paper};
use reentry_station::station::{Prediction, Validation};
use std::fmt::Write as _;

/// The Content-Security-Policy of the page: nothing may load, only inline style.
pub const CSP: &str = "default-src 'none'; style-src 'unsafe-inline'; img-src data:";

const STYLE: &str = r#"
@page { size: A4; margin: 12mm; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", "Liberation Sans", Arial, sans-serif; font-size: 10pt; color: #000; background: #eee; margin: 0; }
.sheet { background: #fff; width: 210mm; min-height: 297mm; margin: 8mm auto; padding: 12mm; }
h1 { font-size: 16pt; margin: 0 0 2mm 0; }
h2 { font-size: 12pt; margin: 5mm 0 2mm 0; border-bottom: 1px solid #000; }
p { margin: 1mm 0; }
table { border-collapse: collapse; width: 100%; margin: 1mm 0 3mm 0; }
caption { text-align: left; font-weight: bold; padding: 1mm 0; }
th, td { border: 1px solid #777; padding: 0.8mm 1.5mm; text-align: left; vertical-align: top; }
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; }
thead th { background: #e8e8e8; }
.verdict { border: 2.5pt solid #000; padding: 3mm 4mm; margin: 3mm 0; }
.verdict .word { font-size: 18pt; font-weight: bold; letter-spacing: 0.05em; }
.verdict.fail { border-style: double; border-width: 5pt; }
.mark { font-weight: bold; }
.note { border-left: 3pt solid #000; padding-left: 2mm; margin: 2mm 0; }
svg.plot { width: 100%; height: auto; display: block; margin: 2mm 0; }
.hash { font-family: "DejaVu Sans Mono", monospace; font-size: 7.5pt; word-break: break-all; }
.cmd { font-family: "DejaVu Sans Mono", monospace; font-size: 8pt; word-break: break-all; background: #f4f4f4; padding: 1mm; margin: 1mm 0; }
.small { font-size: 8.5pt; }
.sign td { height: 12mm; }
@media print {
  body { background: #fff; }
  .sheet { margin: 0; padding: 0; width: auto; min-height: 0; break-after: page; }
  .sheet:last-child { break-after: auto; }
  table, svg.plot, .verdict, figure { break-inside: avoid; }
}
"#;

/// Render the report as one HTML page.
pub fn render(r: &ReportInput) -> String {
    let mut s = String::with_capacity(64 * 1024);
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta http-equiv=\"Content-Security-Policy\" content=\"{CSP}\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>Station report {} — {}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        esc(&r.station),
        esc(&r.generated_utc)
    );
    sheet_summary(&mut s, r);
    sheet_plots(&mut s, r);
    sheet_map(&mut s, r);
    sheet_provenance(&mut s, r);
    s.push_str("</body>\n</html>\n");
    s
}

fn mm(v: f64) -> String {
    format!("{v:.4}")
}

fn sheet_summary(s: &mut String, r: &ReportInput) {
    let _ = writeln!(
        s,
        "<section class=\"sheet\" id=\"summary\">\n<header><h1>Station report: {}</h1>\n\
         <p>Made {} UTC by reentry {}. Cell file SHA-256 <span class=\"hash\">{}</span>.</p></header>",
        esc(&r.station),
        esc(&r.generated_utc),
        esc(&r.tool_version),
        esc(&r.cell_sha256)
    );
    verdict(s, r);
    for n in &r.notes {
        let _ = writeln!(
            s,
            "<p class=\"note\"><span class=\"mark\">Note:</span> {}</p>",
            esc(n)
        );
    }
    summary_table(s, r);
    reentry_tables(s, r);
    let _ = writeln!(
        s,
        "<table class=\"sign\"><caption>Review</caption><thead><tr><th scope=\"col\">role</th>\
         <th scope=\"col\">name</th><th scope=\"col\">date</th><th scope=\"col\">signature</th></tr></thead>\
         <tbody><tr><td>quality engineer</td><td></td><td></td><td></td></tr></tbody></table>\n</section>"
    );
}

fn verdict(s: &mut String, r: &ReportInput) {
    let v = r.verdict();
    let (class, word) = if v.within {
        ("verdict pass", "WITHIN TOLERANCE")
    } else {
        ("verdict fail", "NOT WITHIN TOLERANCE")
    };
    let _ = writeln!(
        s,
        "<div class=\"{class}\" role=\"status\"><p><span class=\"word\" data-figure=\"verdict\">{word}</span></p>\n\
         <p>Drilling tolerance <span data-figure=\"tolerance\">{}</span> mm \
         (cell key <code>compensation.drilling_tolerance_mm</code>).</p>",
        mm(r.tolerance_mm)
    );
    if let Some(re) = &r.reentry {
        let basis = match re.prediction {
            Prediction::Rehearsal => "from the rehearsal of the calibration",
            Prediction::FitOnly => {
                "from the fit alone: station.json has no rehearsal, the arm's error is not \
                 included, so the figure is optimistic"
            }
        };
        let _ = writeln!(
            s,
            "<p>Predicted 95 % error of a drilled hole, worst work hole: \
             <span data-figure=\"predicted-95\">{}</span> mm ({basis}).</p>",
            mm(re.predicted_max_95_mm)
        );
    }
    s.push_str("<ul>\n");
    for c in &v.checks {
        let fig = c
            .value_mm
            .map_or(String::new(), |x| format!(": {} mm", mm(x)));
        let _ = writeln!(
            s,
            "<li><span class=\"mark\">{}</span> {}{fig}{}</li>",
            if c.ok { "✔ pass" } else { "✘ FAIL" },
            esc(&c.what),
            if c.value_mm.is_some() {
                format!(" (limit {} mm)", mm(r.tolerance_mm))
            } else {
                String::new()
            }
        );
    }
    if v.checks.is_empty() {
        s.push_str("<li><span class=\"mark\">✘ FAIL</span> nothing was measured: no validation and no correction</li>\n");
    }
    s.push_str("</ul>\n</div>\n");
}

fn stat_cells(v: Option<&Validation>, key: &str) -> (String, String) {
    match v {
        Some(v) => (
            format!(
                "<td class=\"num\" data-figure=\"{key}-mean\">{}</td>",
                mm(v.error_mm.mean)
            ),
            format!(
                "<td class=\"num\" data-figure=\"{key}-max\">{}</td>",
                mm(v.error_mm.max)
            ),
        ),
        None => (
            "<td class=\"num\">not measured</td>".into(),
            "<td class=\"num\">not measured</td>".into(),
        ),
    }
}

fn summary_table(s: &mut String, r: &ReportInput) {
    s.push_str(
        "<table id=\"summary-table\"><caption>Errors at the validation poses against the paper \
         (Shi, Li, Tian 2022), mm</caption>\n<thead><tr><th scope=\"col\">validation</th>\
         <th scope=\"col\" class=\"num\">paper mean</th><th scope=\"col\" class=\"num\">mean</th>\
         <th scope=\"col\" class=\"num\">paper max</th><th scope=\"col\" class=\"num\">max</th>\
         <th scope=\"col\" class=\"num\">poses</th></tr></thead>\n<tbody>\n",
    );
    // (row, key, validation, paper mean, paper max)
    type Row<'a> = (&'a str, &'a str, Option<&'a Validation>, Option<f64>, f64);
    let rows: [Row<'_>; 3] = [
        (
            "initial calibration (eq. 22)",
            "initial",
            r.initial.as_ref(),
            Some(paper::INITIAL_MEAN),
            paper::INITIAL_MAX,
        ),
        (
            "after re-entry, without compensation",
            "uncompensated",
            r.uncompensated.as_ref(),
            None,
            paper::UNCOMPENSATED_MAX,
        ),
        (
            "after re-entry, compensated (eq. 23)",
            "compensated",
            r.compensated.as_ref(),
            Some(paper::COMPENSATED_MEAN),
            paper::COMPENSATED_MAX,
        ),
    ];
    for (what, key, v, pmean, pmax) in rows {
        let (mean, max) = stat_cells(v, key);
        let _ = writeln!(
            s,
            "<tr><th scope=\"row\">{what}</th><td class=\"num\">{}</td>{mean}<td class=\"num\">{}</td>{max}<td class=\"num\">{}</td></tr>",
            pmean.map_or("—".into(), mm),
            mm(pmax),
            v.map_or("—".into(), |v| v.errors_mm.len().to_string())
        );
    }
    s.push_str(
        "</tbody></table>\n<p class=\"small\">Error: distance between where the tracker saw \
         the TCP and the nominal hole, at poses the cell's validation sampler draws \
         (<code>calibration.validation_poses</code>, <code>validation_seed</code>). The \
         paper gives no mean without compensation.</p>\n",
    );
}

fn reentry_tables(s: &mut String, r: &ReportInput) {
    let _ = writeln!(s, "<h2>Re-entry correction</h2>");
    let Some(re) = &r.reentry else {
        s.push_str("<p>No re-entry correction was given (station only).</p>\n");
        return;
    };
    let k = re.correction;
    let vals = [k.x, k.y, k.z, k.a, k.b, k.c];
    s.push_str(
        "<table id=\"correction\"><caption>ΔT = B'_T_B (calibrated base → current base), \
         compensated ",
    );
    let _ = writeln!(s, "{} UTC</caption>", esc(&re.created_utc));
    s.push_str("<thead><tr><th scope=\"col\"></th>");
    for h in ["X (mm)", "Y (mm)", "Z (mm)", "A (°)", "B (°)", "C (°)"] {
        let _ = write!(s, "<th scope=\"col\" class=\"num\">{h}</th>");
    }
    s.push_str("</tr></thead>\n<tbody><tr><th scope=\"row\">value</th>");
    for (i, v) in vals.iter().enumerate() {
        let d = if i < 3 { 3 } else { 4 };
        let _ = write!(s, "<td class=\"num\" data-figure=\"dt-{i}\">{v:.d$}</td>");
    }
    s.push_str("</tr>\n<tr><th scope=\"row\">standard deviation</th>");
    for (i, v) in re.sd.iter().enumerate() {
        let d = if i < 3 { 4 } else { 5 };
        let _ = write!(s, "<td class=\"num\">{v:.d$}</td>");
    }
    s.push_str("</tr></tbody></table>\n");
    s.push_str(
        "<table id=\"residuals\"><caption>Residuals of the reference holes</caption>\
         <thead><tr><th scope=\"col\">hole</th><th scope=\"col\" class=\"num\">residual (mm)</th>\
         <th scope=\"col\">status</th></tr></thead>\n<tbody>\n",
    );
    for res in &re.residuals {
        let status = if re.removed.contains(&res.name) {
            "<span class=\"mark\">✘ removed</span> (robust fit)"
        } else if res.outlier {
            "<span class=\"mark\">⚠ outlier</span> (χ² test)"
        } else {
            "used"
        };
        let _ = writeln!(
            s,
            "<tr><th scope=\"row\">{}</th><td class=\"num\">{}</td><td>{status}</td></tr>",
            esc(&res.name),
            mm(res.residual_mm)
        );
    }
    let _ = writeln!(
        s,
        "</tbody></table>\n<p>Fit RMS {} mm, σ {} mm.</p>",
        mm(re.rms_mm),
        mm(re.sigma_mm)
    );
    match re.change_sigma_mm {
        Some(c) => {
            let ok = c <= re.change_limit_mm;
            let _ = writeln!(
                s,
                "<p>Change of the reference readings since the rehearsal: σ_n \
                 <span data-figure=\"rehearsal-change\">{}</span> mm per coordinate, limit {} mm \
                 (4 σ of the scanner): <span class=\"mark\">{}</span>.</p>",
                mm(c),
                mm(re.change_limit_mm),
                if ok { "consistent" } else { "CHANGED (forced)" }
            );
        }
        None => s.push_str(
            "<p>No rehearsal in station.json: the change since the calibration cannot be \
             checked.</p>\n",
        ),
    }
    if re.forced {
        s.push_str(
            "<p class=\"note\"><span class=\"mark\">FORCED:</span> this compensation was \
             written past a refusal (compensate --force).</p>\n",
        );
    }
}

fn sheet_plots(s: &mut String, r: &ReportInput) {
    s.push_str("<section class=\"sheet\" id=\"plots\">\n<h2>Errors per validation pose</h2>\n");
    let tol = r.tolerance_mm;
    let empty: Vec<f64> = vec![];
    let errs = |v: &Option<Validation>| v.as_ref().map_or(&empty, |v| &v.errors_mm).clone();
    let (ini, unc, com) = (
        errs(&r.initial),
        errs(&r.uncompensated),
        errs(&r.compensated),
    );
    let mut lower = vec![];
    if r.initial.is_some() {
        lower.push(Series {
            label: "initial calibration (eq. 22)",
            values: &ini,
            style: INITIAL,
        });
    }
    if r.compensated.is_some() {
        lower.push(Series {
            label: "compensated (eq. 23)",
            values: &com,
            style: COMPENSATED,
        });
    }
    let upper = r.uncompensated.as_ref().map(|_| Series {
        label: "after re-entry, without compensation",
        values: &unc,
        style: UNCOMPENSATED,
    });
    let lines_upper = [Line {
        label: "paper max without compensation 2.4154 mm",
        value: paper::UNCOMPENSATED_MAX,
        dash: "2 3",
    }];
    let lines_lower = [
        Line {
            label: "tolerance",
            value: tol,
            dash: "6 3",
        },
        Line {
            label: "paper max compensated 0.4366 mm",
            value: paper::COMPENSATED_MAX,
            dash: "2 3",
        },
    ];
    let desc = format!(
        "Error in mm against the validation pose number.{} Lower panel, on its own axis: \
         {} poses of the initial calibration and {} compensated, with the tolerance {} mm.",
        if upper.is_some() {
            format!(
                " Upper panel: {} poses after the re-entry without compensation.",
                unc.len()
            )
        } else {
            String::new()
        },
        ini.len(),
        com.len(),
        mm(tol)
    );
    s.push_str(&svg::pose_plot(
        upper,
        &lower,
        &lines_upper,
        &lines_lower,
        &desc,
    ));
    s.push_str("<h2>Histogram of errors</h2>\n");
    let desc = format!(
        "Number of validation poses per error bin in mm: initial calibration and compensated, \
         with the tolerance {} mm.",
        mm(tol)
    );
    s.push_str(&svg::histogram(&lower, tol, &desc));
    if let Some(u) = &r.uncompensated {
        let _ = writeln!(
            s,
            "<p class=\"small\">Without compensation (not in the histogram, off its scale): \
             mean {} mm, max {} mm.</p>",
            mm(u.error_mm.mean),
            mm(u.error_mm.max)
        );
    }
    s.push_str("</section>\n");
}

fn sheet_map(s: &mut String, r: &ReportInput) {
    s.push_str("<section class=\"sheet\" id=\"map\">\n<h2>Map of the panel</h2>\n");
    let p = &r.panel;
    let vals: Vec<(f64, &str)> = p
        .work
        .iter()
        .filter_map(|h| h.predicted_95_mm.map(|v| (v, h.name.as_str())))
        .collect();
    let desc = format!(
        "{} work holes in the panel's two principal directions in mm, filled by their \
         predicted 95 % error (light small, dark large); {} reference holes as triangles; {} \
         validation poses as crosses.",
        p.work.len(),
        p.reference.len(),
        p.validation.len()
    );
    s.push_str(&svg::panel_map(p, &desc));
    if let (Some(lo), Some(hi)) = (
        vals.iter().min_by(|a, b| a.0.total_cmp(&b.0)),
        vals.iter().max_by(|a, b| a.0.total_cmp(&b.0)),
    ) {
        let over = vals.iter().filter(|v| v.0 > r.tolerance_mm).count();
        let _ = writeln!(
            s,
            "<p>Predicted 95 % error over {} work holes: from {} mm ({}) to \
             <span data-figure=\"map-max\">{}</span> mm ({}); {over} beyond the tolerance.</p>",
            vals.len(),
            mm(lo.0),
            esc(lo.1),
            mm(hi.0),
            esc(hi.1)
        );
        s.push_str(
            "<p class=\"small\">The prediction covers holes drilled in the arm configuration \
             of the validation poses; it is a share over the holes (about 95 %), not a bound \
             per hole.</p>\n",
        );
    } else {
        s.push_str("<p>No correction given: work holes have no predicted error.</p>\n");
    }
    if p.validation.is_empty() {
        s.push_str("<p class=\"small\">Validation poses: positions not recorded (no rehearsal in station.json).</p>\n");
    }
    if let Some(t) = &r.trend {
        trend(s, t, r.tolerance_mm);
    }
    s.push_str("</section>\n");
}

fn trend(s: &mut String, t: &Trend, tol: f64) {
    s.push_str("<h2>Trend of the station</h2>\n");
    if t.points.is_empty() {
        s.push_str("<p>The registry holds no earlier run of this station.</p>\n");
        return;
    }
    s.push_str(&svg::trend_plot(t, tol));
    s.push_str(
        "<table id=\"trend\"><caption>Earlier runs</caption><thead><tr><th scope=\"col\">#</th>\
         <th scope=\"col\">UTC</th><th scope=\"col\">run</th><th scope=\"col\" class=\"num\">\
         predicted 95 % (mm)</th><th scope=\"col\" class=\"num\">measured max (mm)</th></tr></thead><tbody>\n",
    );
    let opt = |v: Option<f64>| v.map_or("—".into(), mm);
    for (i, p) in t.points.iter().enumerate() {
        let _ = writeln!(
            s,
            "<tr><td class=\"num\">{}</td><td>{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td></tr>",
            i + 1,
            esc(&p.utc),
            esc(&p.label),
            opt(p.predicted_95_mm),
            opt(p.measured_max_mm)
        );
    }
    s.push_str("</tbody></table>\n");
}

fn sheet_provenance(s: &mut String, r: &ReportInput) {
    s.push_str(
        "<section class=\"sheet\" id=\"provenance\">\n<h2>Provenance</h2>\n\
         <table id=\"files\"><caption>Files: results the report read (SHA-256 computed now) \
         and the inputs their provenance records</caption>\n<thead><tr><th scope=\"col\">role</th>\
         <th scope=\"col\">path</th><th scope=\"col\">recorded in</th><th scope=\"col\">SHA-256</th>\
         <th scope=\"col\">file now</th></tr></thead>\n<tbody>\n",
    );
    for f in &r.files {
        let now = match f.unchanged {
            Some(true) => "same",
            Some(false) => "<span class=\"mark\">CHANGED</span>",
            None => "not checked",
        };
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td class=\"hash\">{}</td><td>{}</td><td class=\"hash\">{}</td><td>{now}</td></tr>",
            esc(&f.role),
            esc(&f.path),
            esc(&f.recorded_in),
            esc(&f.sha256)
        );
    }
    let _ = writeln!(
        s,
        "</tbody></table>\n<p>Report made {} UTC by reentry {}; cell file SHA-256 \
         <span class=\"hash\" data-figure=\"cell-sha256\">{}</span>.</p>\n<h2>Commands</h2>",
        esc(&r.generated_utc),
        esc(&r.tool_version),
        esc(&r.cell_sha256)
    );
    for c in &r.commands {
        let _ = writeln!(s, "<p class=\"cmd\">{}</p>", esc(c));
    }
    s.push_str(
        "<p class=\"small\">Error model of the figures: measured errors are tracker readings \
         (with their noise) against nominal holes; the predicted 95 % error is the \
         rehearsal's quantile of the compensated validation errors combined with the \
         re-entry fit's registration error at each hole (see docs/report.md).</p>\n</section>\n",
    );
}
