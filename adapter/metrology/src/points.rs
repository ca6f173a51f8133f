//! Points and holes CSV files (docs/contracts.md, Files).
//!
//! - Points: header `name,x,y,z` with optional `weight`, `sigma` (mm) and `angle` (the
//!   commanded joint angle of a sweep point, degrees) columns.
//! - Holes: header `name,x,y,z,i,j,k` (position and unit axis pointing out of the
//!   material, in {P}) with optional `diameter`, `depth`.
//!
//! Lines starting with `#` are comments; blank lines are skipped; columns may come in any
//! order; unknown columns are ignored (tracker software exports extras). Every error names
//! the file, the line and the field. Pairs of point files are matched by name, never by
//! row order ([`match_by_name`]). This module reads and writes files; it does no fitting.

use crate::error::{Error, Location, Result};
use crate::text::read_text;
use nalgebra::{Unit, Vector3};
use std::collections::{HashMap, HashSet};
use std::fmt::Write as _;
use std::path::Path;

/// One named point of a points file.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedPoint {
    /// Point name (unique in its file).
    pub name: String,
    /// Coordinates, mm.
    pub p: Vector3<f64>,
    /// 1-σ measurement uncertainty, mm (`sigma` column).
    pub sigma: Option<f64>,
    /// Fit weight (`weight` column).
    pub weight: Option<f64>,
    /// Commanded joint angle of a sweep point, degrees (`angle` column).
    pub angle: Option<f64>,
    /// 1-based line number in its file.
    pub line: usize,
}

impl NamedPoint {
    /// A point with only a name and coordinates.
    pub fn new(name: impl Into<String>, p: Vector3<f64>) -> Self {
        Self {
            name: name.into(),
            p,
            sigma: None,
            weight: None,
            angle: None,
            line: 0,
        }
    }

    /// The fit weight of this point: `weight`, else 1/σ², else `None`.
    pub fn fit_weight(&self) -> Option<f64> {
        self.weight.or_else(|| self.sigma.map(|s| 1.0 / (s * s)))
    }
}

/// The points of one file, with the file's name for error messages.
#[derive(Debug, Clone, PartialEq)]
pub struct PointSet {
    /// File path or source name.
    pub source: String,
    /// The points in file order.
    pub points: Vec<NamedPoint>,
}

impl PointSet {
    /// The point of a name.
    pub fn by_name(&self, name: &str) -> Option<&NamedPoint> {
        self.points.iter().find(|p| p.name == name)
    }

    /// The coordinates in file order.
    pub fn coords(&self) -> Vec<Vector3<f64>> {
        self.points.iter().map(|p| p.p).collect()
    }
}

/// One hole of a holes file.
#[derive(Debug, Clone, PartialEq)]
pub struct Hole {
    /// Hole name (unique in its file).
    pub name: String,
    /// Position on the surface, mm, in {P}.
    pub p: Vector3<f64>,
    /// Unit axis pointing out of the material, in {P}.
    pub axis: Unit<Vector3<f64>>,
    /// Diameter, mm.
    pub diameter: Option<f64>,
    /// Depth, mm.
    pub depth: Option<f64>,
    /// 1-based line number in its file.
    pub line: usize,
}

/// One data row: its 1-based line number and its trimmed fields (borrowed from the text).
type Row<'t> = (usize, Vec<&'t str>);

/// A parsed CSV with a header: the header's column index per name and the data rows.
struct Table<'a, 't> {
    origin: &'a str,
    columns: HashMap<String, usize>,
    rows: Vec<Row<'t>>,
}

impl<'a, 't> Table<'a, 't> {
    fn parse(text: &'t str, origin: &'a str) -> Result<Self> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let Some((hline, header)) = lines.next() else {
            return Err(Error::input(
                Location::file(origin),
                "empty file: no header line",
            ));
        };
        let mut columns = HashMap::new();
        for (i, name) in header.split(',').enumerate() {
            let name = name.trim().to_ascii_lowercase();
            if columns.insert(name.clone(), i).is_some() {
                return Err(Error::input(
                    Location::file(origin).at_line(hline).at_field(name),
                    "column appears twice in the header",
                ));
            }
        }
        let rows = lines
            .map(|(n, l)| (n, l.split(',').map(str::trim).collect()))
            .collect();
        Ok(Self {
            origin,
            columns,
            rows,
        })
    }

    fn require(&self, names: &[&str]) -> Result<()> {
        for n in names {
            if !self.columns.contains_key(*n) {
                return Err(Error::input(
                    Location::file(self.origin).at_field(*n),
                    format!("missing column (header needs {})", names.join(",")),
                ));
            }
        }
        Ok(())
    }

    fn text(&self, row: &Row<'t>, col: &str) -> Result<Option<&'t str>> {
        let Some(&i) = self.columns.get(col) else {
            return Ok(None);
        };
        match row.1.get(i) {
            Some(s) if !s.is_empty() => Ok(Some(*s)),
            Some(_) => Ok(None),
            None => Err(Error::input(
                Location::file(self.origin).at_line(row.0).at_field(col),
                format!(
                    "row has {} fields, header has {}",
                    row.1.len(),
                    self.columns.len()
                ),
            )),
        }
    }

    fn num(&self, row: &Row<'t>, col: &str) -> Result<Option<f64>> {
        let Some(s) = self.text(row, col)? else {
            return Ok(None);
        };
        let loc = || Location::file(self.origin).at_line(row.0).at_field(col);
        let v: f64 = s
            .parse()
            .map_err(|_| Error::input(loc(), format!("`{s}` is not a number")))?;
        if !v.is_finite() {
            return Err(Error::input(loc(), format!("`{s}` is not finite")));
        }
        Ok(Some(v))
    }

    fn req_num(&self, row: &Row<'t>, col: &str) -> Result<f64> {
        self.num(row, col)?.ok_or_else(|| {
            Error::input(
                Location::file(self.origin).at_line(row.0).at_field(col),
                "empty value",
            )
        })
    }

    fn req_vec3(&self, row: &Row<'t>, cols: [&str; 3]) -> Result<Vector3<f64>> {
        Ok(Vector3::new(
            self.req_num(row, cols[0])?,
            self.req_num(row, cols[1])?,
            self.req_num(row, cols[2])?,
        ))
    }

    fn name(&self, row: &Row<'t>, seen: &mut HashSet<&'t str>) -> Result<String> {
        let loc = || Location::file(self.origin).at_line(row.0).at_field("name");
        let name = self
            .text(row, "name")?
            .ok_or_else(|| Error::input(loc(), "empty name"))?;
        if !seen.insert(name) {
            return Err(Error::input(loc(), format!("duplicated name `{name}`")));
        }
        Ok(name.to_string())
    }
}

/// Parse a points file; `origin` names it in errors.
pub fn parse_points(text: &str, origin: &str) -> Result<PointSet> {
    let t = Table::parse(text, origin)?;
    t.require(&["name", "x", "y", "z"])?;
    let mut seen = HashSet::with_capacity(t.rows.len());
    let mut points = Vec::with_capacity(t.rows.len());
    for row in &t.rows {
        let name = t.name(row, &mut seen)?;
        let p = t.req_vec3(row, ["x", "y", "z"])?;
        let sigma = t.num(row, "sigma")?;
        let weight = t.num(row, "weight")?;
        for (col, v) in [("sigma", sigma), ("weight", weight)] {
            if matches!(v, Some(v) if v <= 0.0) {
                return Err(Error::input(
                    Location::file(origin).at_line(row.0).at_field(col),
                    "must be positive",
                ));
            }
        }
        points.push(NamedPoint {
            name,
            p,
            sigma,
            weight,
            angle: t.num(row, "angle")?,
            line: row.0,
        });
    }
    if points.is_empty() {
        return Err(Error::input(
            Location::file(origin),
            "no points after the header",
        ));
    }
    Ok(PointSet {
        source: origin.to_string(),
        points,
    })
}

/// Read a points file.
pub fn read_points(path: &Path) -> Result<PointSet> {
    let text = read_text(path)?;
    parse_points(&text, &path.display().to_string())
}

/// Parse a holes file; `origin` names it in errors.
pub fn parse_holes(text: &str, origin: &str) -> Result<Vec<Hole>> {
    let t = Table::parse(text, origin)?;
    t.require(&["name", "x", "y", "z", "i", "j", "k"])?;
    let mut seen = HashSet::with_capacity(t.rows.len());
    let mut holes = Vec::with_capacity(t.rows.len());
    for row in &t.rows {
        let name = t.name(row, &mut seen)?;
        let p = t.req_vec3(row, ["x", "y", "z"])?;
        let a = t.req_vec3(row, ["i", "j", "k"])?;
        let norm = a.norm();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(Error::input(
                Location::file(origin).at_line(row.0).at_field("i,j,k"),
                format!("hole axis is not a unit vector (length {norm:.6})"),
            ));
        }
        holes.push(Hole {
            name,
            p,
            axis: Unit::new_normalize(a),
            diameter: t.num(row, "diameter")?,
            depth: t.num(row, "depth")?,
            line: row.0,
        });
    }
    if holes.is_empty() {
        return Err(Error::input(
            Location::file(origin),
            "no holes after the header",
        ));
    }
    Ok(holes)
}

/// Read a holes file.
pub fn read_holes(path: &Path) -> Result<Vec<Hole>> {
    let text = read_text(path)?;
    parse_holes(&text, &path.display().to_string())
}

/// Pair the points of two files by name, in the order of `from`. Refuses names present in
/// one file only (the first such point of `from`, else of `to`). Linear in the number of
/// points: one hash index per file.
pub fn match_by_name(from: &PointSet, to: &PointSet) -> Result<Vec<(NamedPoint, NamedPoint)>> {
    let index: HashMap<&str, &NamedPoint> =
        to.points.iter().map(|p| (p.name.as_str(), p)).collect();
    let from_names: HashSet<&str> = from.points.iter().map(|p| p.name.as_str()).collect();
    let mut pairs = Vec::with_capacity(from.points.len());
    for p in &from.points {
        let Some(q) = index.get(p.name.as_str()) else {
            return Err(Error::input(
                Location::file(&from.source)
                    .at_line(p.line)
                    .at_field("name"),
                format!("`{}` has no match in {}", p.name, to.source),
            ));
        };
        pairs.push((p.clone(), (*q).clone()));
    }
    if let Some(q) = to
        .points
        .iter()
        .find(|q| !from_names.contains(q.name.as_str()))
    {
        return Err(Error::input(
            Location::file(&to.source).at_line(q.line).at_field("name"),
            format!("`{}` has no match in {}", q.name, from.source),
        ));
    }
    Ok(pairs)
}

/// Format a points file (6 decimals; `sigma` and `angle` columns when any point has them).
pub fn format_points(points: &[NamedPoint]) -> String {
    let has_sigma = points.iter().any(|p| p.sigma.is_some());
    let has_angle = points.iter().any(|p| p.angle.is_some());
    let mut s = String::from("name,x,y,z");
    if has_sigma {
        s.push_str(",sigma");
    }
    if has_angle {
        s.push_str(",angle");
    }
    s.push('\n');
    for p in points {
        let _ = write!(s, "{},{:.6},{:.6},{:.6}", p.name, p.p.x, p.p.y, p.p.z);
        if has_sigma {
            let _ = write!(
                s,
                ",{}",
                p.sigma.map(|v| format!("{v:.6}")).unwrap_or_default()
            );
        }
        if has_angle {
            let _ = write!(
                s,
                ",{}",
                p.angle.map(|v| format!("{v:.6}")).unwrap_or_default()
            );
        }
        s.push('\n');
    }
    s
}

/// Format a holes file (6 decimals for positions, 9 for axes).
pub fn format_holes(holes: &[Hole]) -> String {
    let mut s = String::from("name,x,y,z,i,j,k,diameter,depth\n");
    for h in holes {
        let a = h.axis.into_inner();
        let _ = writeln!(
            s,
            "{},{:.6},{:.6},{:.6},{:.9},{:.9},{:.9},{},{}",
            h.name,
            h.p.x,
            h.p.y,
            h.p.z,
            a.x,
            a.y,
            a.z,
            h.diameter.map(|v| format!("{v:.3}")).unwrap_or_default(),
            h.depth.map(|v| format!("{v:.3}")).unwrap_or_default(),
        );
    }
    s
}

/// A name made printable ASCII for comments and messages (other characters become `?`).
pub fn printable(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_graphic() || c == ' ' {
                c
            } else {
                '?'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(r: Result<impl std::fmt::Debug>) -> String {
        match r {
            Ok(v) => panic!("expected an error, got {v:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn parses_points_with_comments_any_column_order_and_extras() {
        let ps = parse_points(
            "# exported\nx,name,y,z,sigma,extra\n1,a,2,3,0.01,foo\n\n4,b,5,6,,\n",
            "f.csv",
        )
        .unwrap();
        assert_eq!(ps.points.len(), 2);
        assert_eq!(ps.points[0].p, Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(ps.points[0].sigma, Some(0.01));
        assert_eq!(ps.points[0].line, 3);
        assert_eq!(ps.points[1].sigma, None);
        assert!((ps.points[0].fit_weight().unwrap() - 1e4).abs() < 1e-6);
    }

    #[test]
    fn point_errors_name_file_line_and_field() {
        assert_eq!(
            err(parse_points("name,x,y,z\na,1,2,zz\n", "f.csv")),
            "f.csv:2: field `z`: `zz` is not a number"
        );
        assert_eq!(
            err(parse_points("name,x,y,z\na,1,2,3\na,1,2,3\n", "f.csv")),
            "f.csv:3: field `name`: duplicated name `a`"
        );
        assert_eq!(
            err(parse_points("name,x,y\na,1,2\n", "f.csv")),
            "f.csv: field `z`: missing column (header needs name,x,y,z)"
        );
        assert!(err(parse_points("name,x,y,z\na,1,2,NaN\n", "f.csv")).contains("not finite"));
        assert!(err(parse_points("name,x,y,z\na,1,2\n", "f.csv")).starts_with("f.csv:2"));
        assert!(err(parse_points("# only\n", "f.csv")).contains("empty file"));
    }

    #[test]
    fn matches_by_name_not_order() {
        let a = parse_points("name,x,y,z\np,1,0,0\nq,0,1,0\n", "a.csv").unwrap();
        let b = parse_points("name,x,y,z\nq,0,2,0\np,2,0,0\n", "b.csv").unwrap();
        let pairs = match_by_name(&a, &b).unwrap();
        assert_eq!(pairs[0].0.name, "p");
        assert_eq!(pairs[0].1.p, Vector3::new(2.0, 0.0, 0.0));
        let c = parse_points("name,x,y,z\nq,0,2,0\nr,2,0,0\n", "c.csv").unwrap();
        assert_eq!(
            err(match_by_name(&a, &c)),
            "a.csv:2: field `name`: `p` has no match in c.csv"
        );
        // A name only in the second file: named by that file's line, after every point of
        // the first found its match.
        let d = parse_points("name,x,y,z\nq,0,2,0\np,2,0,0\ns,1,1,1\n", "d.csv").unwrap();
        assert_eq!(
            err(match_by_name(&a, &d)),
            "d.csv:4: field `name`: `s` has no match in a.csv"
        );
        assert_eq!(
            err(match_by_name(&d, &b)),
            "d.csv:4: field `name`: `s` has no match in b.csv"
        );
    }

    #[test]
    fn holes_round_trip_and_refuse_non_unit_axis() {
        let holes = parse_holes(
            "name,x,y,z,i,j,k,diameter\nH1,1,2,3,0,0,1,6.35\nH2,4,5,6,0.6,0.8,0,\n",
            "h.csv",
        )
        .unwrap();
        assert_eq!(holes[0].diameter, Some(6.35));
        let back = parse_holes(&format_holes(&holes), "h2.csv").unwrap();
        for (a, b) in holes.iter().zip(&back) {
            assert_eq!(a.name, b.name);
            assert!((a.p - b.p).norm() < 1e-9);
            assert!((a.axis.into_inner() - b.axis.into_inner()).norm() < 1e-9);
        }
        assert!(
            err(parse_holes("name,x,y,z,i,j,k\nH,0,0,0,0,0,2\n", "h.csv"))
                .starts_with("h.csv:2: field `i,j,k`: hole axis is not a unit vector")
        );
    }

    #[test]
    fn points_round_trip() {
        let mut p = NamedPoint::new("s1", Vector3::new(1.5, -2.25, 1e4));
        p.angle = Some(-10.0);
        let back = parse_points(&format_points(&[p.clone()]), "x").unwrap();
        assert_eq!(back.points[0].angle, Some(-10.0));
        assert!((back.points[0].p - p.p).norm() < 1e-6);
    }
}
