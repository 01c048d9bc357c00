//! Line plots as SVG: a top view (x-y), a front view (x-z, one panel per drone) and a 3D view (an
//! oblique projection with a floor grid), reference paths dashed, flown paths solid, one colour
//! per drone.

use geometry::Vec3;
use std::fmt::Write;

/// One drone's two paths.
pub struct Series<'a> {
    /// The drone's name in the legend.
    pub label: &'a str,
    /// The path it was to fly (world frame, metres), drawn dashed.
    pub reference: &'a [Vec3],
    /// The path it flew (world frame, metres), drawn solid.
    pub flown: &'a [Vec3],
}

const COLOURS: [&str; 6] = [
    "#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf",
];
const W: f64 = 720.0;
const H: f64 = 540.0;
const M: f64 = 60.0;

/// The opening of a plot `width` wide: the SVG element, a white page, the title on top.
fn open(width: f64, title: &str) -> String {
    let mut svg = String::new();
    let _ = write!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{H}" viewBox="0 0 {width} {H}" font-family="sans-serif" font-size="13">"#
    );
    let _ = write!(
        svg,
        r#"<rect width="100%" height="100%" fill="white"/><text x="{}" y="28" text-anchor="middle" font-size="16">{title}</text>"#,
        width / 2.0
    );
    svg
}

/// One line through points already on the page.
fn polyline(
    svg: &mut String,
    page: impl Iterator<Item = (f64, f64)>,
    colour: &str,
    dash: &str,
    width: f64,
) {
    let d: Vec<String> = page.map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
    let _ = write!(
        svg,
        r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="{width}" stroke-dasharray="{dash}"/>"#,
        d.join(" ")
    );
}

/// A frame with tick labels over the visible data range `(x0, x1, y0, y1)`.
fn frame(
    svg: &mut String,
    px: &dyn Fn((f64, f64)) -> (f64, f64),
    (x0, x1, y0, y1): (f64, f64, f64, f64),
) {
    let _ = write!(
        svg,
        r##"<rect x="{M}" y="{M}" width="{}" height="{}" fill="none" stroke="#999"/>"##,
        W - 2.0 * M,
        H - 2.0 * M
    );
    for k in 0..=4 {
        let fx = x0 + (x1 - x0) * k as f64 / 4.0;
        let fy = y0 + (y1 - y0) * k as f64 / 4.0;
        let (tx, _) = px((fx, y0));
        let (_, ty) = px((x0, fy));
        let _ = write!(
            svg,
            r##"<text x="{tx:.1}" y="{:.1}" text-anchor="middle" fill="#555">{fx:.2}</text>"##,
            H - M + 18.0
        );
        let _ = write!(
            svg,
            r##"<text x="{:.1}" y="{:.1}" text-anchor="end" fill="#555">{fy:.2}</text>"##,
            M - 6.0,
            ty + 4.0
        );
    }
}

/// Maps world points to the page through `project`, fitted to the page with equal scales.
fn draw(
    title: &str,
    axes: (&str, &str),
    series: &[Series],
    project: impl Fn(Vec3) -> (f64, f64),
    grid: Option<(Vec3, Vec3)>,
) -> String {
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.reference.iter().chain(s.flown.iter()))
        .map(|p| project(*p))
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = all.iter().fold(
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
        |(a, b, c, d), (x, y)| (a.min(*x), b.max(*x), c.min(*y), d.max(*y)),
    );
    if all.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = 0.05 * (x1 - x0).max(y1 - y0).max(0.1);
    let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    let scale = ((W - 2.0 * M) / (x1 - x0)).min((H - 2.0 * M) / (y1 - y0));
    // Equal scales leave room on one axis: centre the data and label what is visible.
    let (vw, vh) = ((W - 2.0 * M) / scale, (H - 2.0 * M) / scale);
    let (x0, y0) = (x0 - (vw - (x1 - x0)) / 2.0, y0 - (vh - (y1 - y0)) / 2.0);
    let (x1, y1) = (x0 + vw, y0 + vh);
    let px = |(x, y): (f64, f64)| (M + (x - x0) * scale, H - M - (y - y0) * scale);
    let mut svg = open(W, title);
    if let Some((lo, hi)) = grid {
        // Floor grid every 0.5 m, for depth in the 3D view.
        let step = 0.5;
        let (gx0, gx1) = ((lo.x / step).floor() * step, (hi.x / step).ceil() * step);
        let (gy0, gy1) = ((lo.y / step).floor() * step, (hi.y / step).ceil() * step);
        let mut x = gx0;
        while x <= gx1 + 1e-9 {
            let (a, b) = (
                px(project(Vec3::new(x, gy0, 0.0))),
                px(project(Vec3::new(x, gy1, 0.0))),
            );
            let _ = write!(
                svg,
                r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#ddd"/>"##,
                a.0, a.1, b.0, b.1
            );
            x += step;
        }
        let mut y = gy0;
        while y <= gy1 + 1e-9 {
            let (a, b) = (
                px(project(Vec3::new(gx0, y, 0.0))),
                px(project(Vec3::new(gx1, y, 0.0))),
            );
            let _ = write!(
                svg,
                r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#ddd"/>"##,
                a.0, a.1, b.0, b.1
            );
            y += step;
        }
    } else {
        frame(&mut svg, &px, (x0, x1, y0, y1));
    }
    let _ = write!(
        svg,
        r##"<text x="{}" y="{}" text-anchor="middle">{}</text>"##,
        W / 2.0,
        H - 14.0,
        axes.0
    );
    let _ = write!(
        svg,
        r##"<text x="18" y="{}" transform="rotate(-90 18 {})" text-anchor="middle">{}</text>"##,
        H / 2.0,
        H / 2.0,
        axes.1
    );
    let line = |svg: &mut String, pts: &[Vec3], colour: &str, dash: &str, width: f64| {
        if pts.is_empty() {
            return;
        }
        polyline(
            svg,
            pts.iter().map(|p| px(project(*p))),
            colour,
            dash,
            width,
        );
    };
    for (i, s) in series.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        line(&mut svg, s.flown, c, "none", 1.6);
        line(&mut svg, s.reference, "#222", "6 4", 1.2);
        let y = 50.0 + 18.0 * i as f64;
        let _ = write!(
            svg,
            r#"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="{c}" stroke-width="3"/><text x="{}" y="{}">{} flown</text>"#,
            W - 170.0,
            y - 4.0,
            W - 145.0,
            y - 4.0,
            W - 140.0,
            y,
            s.label
        );
    }
    let y = 50.0 + 18.0 * series.len() as f64;
    let _ = write!(
        svg,
        r##"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="#222" stroke-dasharray="6 4"/><text x="{}" y="{}">reference</text></svg>"##,
        W - 170.0,
        y - 4.0,
        W - 145.0,
        y - 4.0,
        W - 140.0,
        y
    );
    svg
}

/// Top view: world x to the right, y up.
pub fn top_view(title: &str, series: &[Series]) -> String {
    draw(title, ("x (m)", "y (m)"), series, |p| (p.x, p.y), None)
}

/// 3D view: an oblique projection (x to the right, y receding at 35 degrees, z up) over a floor
/// grid.
pub fn view_3d(title: &str, series: &[Series]) -> String {
    let (c, s) = (
        35f64.to_radians().cos() * 0.6,
        35f64.to_radians().sin() * 0.6,
    );
    let pts: Vec<Vec3> = series
        .iter()
        .flat_map(|s| s.reference.iter().chain(s.flown.iter()).copied())
        .collect();
    let lo = pts.iter().fold(Vec3::new(f64::MAX, f64::MAX, 0.0), |a, p| {
        Vec3::new(a.x.min(p.x), a.y.min(p.y), 0.0)
    });
    let hi = pts.iter().fold(Vec3::new(f64::MIN, f64::MIN, 0.0), |a, p| {
        Vec3::new(a.x.max(p.x), a.y.max(p.y), 0.0)
    });
    let grid = (!pts.is_empty()).then_some((lo, hi));
    draw(
        title,
        ("x (m), y receding", "z (m)"),
        series,
        move |p| (p.x + c * p.y, p.z + s * p.y),
        grid,
    )
}

/// Front view: world x to the right, z up, one panel per drone side by side at one scale, so
/// letters flown upright in the x-z plane read as written (the top view shows them as lines).
pub fn front_view(title: &str, series: &[Series]) -> String {
    let n = series.len().max(1) as f64;
    let (width, gap, top, bottom) = ((280.0 * n + 2.0 * M).max(W), 30.0, 80.0, 50.0);
    let pw = (width - 2.0 * M - gap * (n - 1.0)) / n;
    let ph = H - top - bottom;
    // Each panel's data extent, padded; one scale that fits the widest and the tallest.
    let extents: Vec<(f64, f64, f64, f64)> = series
        .iter()
        .map(|s| {
            let pts: Vec<(f64, f64)> = s
                .reference
                .iter()
                .chain(s.flown.iter())
                .map(|p| (p.x, p.z))
                .collect();
            let e = pts.iter().fold(
                (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
                |(a, b, c, d), (x, z)| (a.min(*x), b.max(*x), c.min(*z), d.max(*z)),
            );
            let e = if pts.is_empty() {
                (0.0, 1.0, 0.0, 1.0)
            } else {
                e
            };
            let pad = 0.08 * (e.1 - e.0).max(e.3 - e.2).max(0.1);
            (e.0 - pad, e.1 + pad, e.2 - pad, e.3 + pad)
        })
        .collect();
    let scale = extents
        .iter()
        .map(|(x0, x1, z0, z1)| (pw / (x1 - x0)).min(ph / (z1 - z0)))
        .fold(f64::MAX, f64::min);
    let mut svg = open(width, title);
    for (i, (s, (x0, x1, z0, z1))) in series.iter().zip(&extents).enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        let left = M + i as f64 * (pw + gap);
        // Centre the data in its panel; label what is visible.
        let (vx0, vz0) = (
            (x0 + x1) / 2.0 - pw / scale / 2.0,
            (z0 + z1) / 2.0 - ph / scale / 2.0,
        );
        let px = |p: &Vec3| (left + (p.x - vx0) * scale, top + ph - (p.z - vz0) * scale);
        let _ = write!(
            svg,
            r##"<rect x="{left:.1}" y="{top}" width="{pw:.1}" height="{ph}" fill="none" stroke="#999"/>"##
        );
        let _ = write!(
            svg,
            r#"<text x="{:.1}" y="{}" text-anchor="middle" fill="{c}" font-size="14">{}</text>"#,
            left + pw / 2.0,
            top - 8.0,
            s.label
        );
        for k in 0..=2 {
            let fx = vx0 + pw / scale * k as f64 / 2.0;
            let fz = vz0 + ph / scale * k as f64 / 2.0;
            let anchor = ["start", "middle", "end"][k];
            let _ = write!(
                svg,
                r##"<text x="{:.1}" y="{:.1}" text-anchor="{anchor}" fill="#555">{fx:.2}</text>"##,
                left + pw * k as f64 / 2.0,
                top + ph + 16.0
            );
            if i == 0 {
                let _ = write!(
                    svg,
                    r##"<text x="{:.1}" y="{:.1}" text-anchor="end" fill="#555">{fz:.2}</text>"##,
                    left - 6.0,
                    top + ph - ph * k as f64 / 2.0 + 4.0
                );
            }
        }
        for (pts, colour, dash, w) in [(s.flown, c, "none", 1.6), (s.reference, "#222", "6 4", 1.2)]
        {
            if pts.is_empty() {
                continue;
            }
            polyline(&mut svg, pts.iter().map(&px), colour, dash, w);
        }
    }
    let _ = write!(
        svg,
        r##"<text x="{}" y="{}" text-anchor="middle">x (m); flown solid, reference dashed</text>"##,
        width / 2.0,
        H - 10.0
    );
    let _ = write!(
        svg,
        r##"<text x="16" y="{}" transform="rotate(-90 16 {})" text-anchor="middle">z (m)</text></svg>"##,
        top + ph / 2.0,
        top + ph / 2.0
    );
    svg
}

/// Whether a top view shows the paths as more than lines ([`geometry::top_view_shows`] over
/// each drone's reference and flown path together).
pub fn top_view_shows(series: &[Series]) -> bool {
    geometry::top_view_shows(series.iter().map(|s| s.reference.iter().chain(s.flown)))
}

/// One line of a [`lines`] plot.
pub struct Line<'a> {
    /// The line's name in the legend.
    pub label: &'a str,
    /// Its points (x, y), in the axes' units.
    pub points: &'a [(f64, f64)],
    /// Drawn dashed rather than solid.
    pub dashed: bool,
}

/// A plain line plot with a frame and tick labels; `equal` keeps one scale on both axes (maps),
/// otherwise each axis fits its data (quantities over time).
pub fn lines(title: &str, axes: (&str, &str), series: &[Line], equal: bool) -> String {
    lines_and_dots(title, axes, series, ("", &[]), equal)
}

/// [`lines`] over a cloud of grey dots (a map's landmarks under its trajectory), labelled
/// `dots.0`.
pub fn lines_and_dots(
    title: &str,
    axes: (&str, &str),
    series: &[Line],
    dots: (&str, &[(f64, f64)]),
    equal: bool,
) -> String {
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|l| l.points.iter().copied())
        .chain(dots.1.iter().copied())
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = all.iter().fold(
        (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
        |(a, b, c, d), (x, y)| (a.min(*x), b.max(*x), c.min(*y), d.max(*y)),
    );
    if all.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let (px_, py_) = (0.05 * (x1 - x0).max(1e-3), 0.05 * (y1 - y0).max(1e-3));
    let (mut x0, mut x1, mut y0, mut y1) = (x0 - px_, x1 + px_, y0 - py_, y1 + py_);
    let (mut sx, mut sy) = ((W - 2.0 * M) / (x1 - x0), (H - 2.0 * M) / (y1 - y0));
    if equal {
        let s = sx.min(sy);
        let (vw, vh) = ((W - 2.0 * M) / s, (H - 2.0 * M) / s);
        (x0, y0) = (x0 - (vw - (x1 - x0)) / 2.0, y0 - (vh - (y1 - y0)) / 2.0);
        (x1, y1) = (x0 + vw, y0 + vh);
        (sx, sy) = (s, s);
    }
    let px = |(x, y): (f64, f64)| (M + (x - x0) * sx, H - M - (y - y0) * sy);
    let mut svg = open(W, title);
    frame(&mut svg, &px, (x0, x1, y0, y1));
    let _ = write!(
        svg,
        r##"<text x="{}" y="{}" text-anchor="middle">{}</text>"##,
        W / 2.0,
        H - 14.0,
        axes.0
    );
    let _ = write!(
        svg,
        r##"<text x="18" y="{}" transform="rotate(-90 18 {})" text-anchor="middle">{}</text>"##,
        H / 2.0,
        H / 2.0,
        axes.1
    );
    for &p in dots
        .1
        .iter()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
    {
        let (x, y) = px(p);
        let _ = write!(
            svg,
            r##"<circle cx="{x:.1}" cy="{y:.1}" r="1" fill="#999"/>"##
        );
    }
    if !dots.1.is_empty() {
        let y = 50.0 + 18.0 * series.len() as f64;
        let _ = write!(
            svg,
            r##"<circle cx="{}" cy="{}" r="3" fill="#999"/><text x="{}" y="{}">{}</text>"##,
            W - 237.0,
            y - 4.0,
            W - 220.0,
            y,
            dots.0
        );
    }
    for (i, l) in series.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        let dash = if l.dashed { "6 4" } else { "none" };
        let finite = l
            .points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        polyline(&mut svg, finite.map(|p| px(*p)), c, dash, 1.5);
        let y = 50.0 + 18.0 * i as f64;
        let _ = write!(
            svg,
            r#"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="{c}" stroke-width="3" stroke-dasharray="{dash}"/><text x="{}" y="{}">{}</text>"#,
            W - 250.0,
            y - 4.0,
            W - 225.0,
            y - 4.0,
            W - 220.0,
            y,
            l.label
        );
    }
    svg.push_str("</svg>");
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_well_formed_svg_with_every_series() {
        let r = [Vec3::ZERO, Vec3::new(1.0, 0.0, 1.0)];
        let f = [Vec3::new(0.0, 0.01, 0.0), Vec3::new(1.0, 0.0, 0.99)];
        let s = [
            Series {
                label: "d1 N",
                reference: &r,
                flown: &f,
            },
            Series {
                label: "d2 T",
                reference: &r,
                flown: &f,
            },
        ];
        for svg in [top_view("t", &s), view_3d("t", &s)] {
            assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
            assert_eq!(svg.matches("<polyline").count(), 4);
            assert!(svg.contains("d2 T flown"));
        }
        let svg = front_view("t", &s);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>"));
        assert_eq!(svg.matches("<polyline").count(), 4);
        assert!(svg.contains(">d2 T</text>"));
    }

    /// The polyline points of one front-view panel, in page coordinates.
    fn polylines(svg: &str) -> Vec<Vec<(f64, f64)>> {
        svg.split("<polyline points=\"")
            .skip(1)
            .map(|p| {
                p.split('"')
                    .next()
                    .unwrap()
                    .split(' ')
                    .map(|xy| {
                        let (x, y) = xy.split_once(',').unwrap();
                        (x.parse().unwrap(), y.parse().unwrap())
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn the_front_view_shows_an_upright_letter_upright_in_its_own_panel() {
        // An N in the x-z plane (y constant), two drones 1 m apart in y: the top view would be
        // two flat lines on top of each other.
        let n = [
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(0.0, 0.0, 1.7),
            Vec3::new(0.6, 0.0, 1.0),
            Vec3::new(0.6, 0.0, 1.7),
        ];
        let n2: Vec<Vec3> = n.iter().map(|p| *p + Vec3::new(0.0, 1.0, 0.0)).collect();
        let s = [
            Series {
                label: "d1 N",
                reference: &n,
                flown: &n,
            },
            Series {
                label: "d2 N",
                reference: &n2,
                flown: &n2,
            },
        ];
        let lines = polylines(&front_view("t", &s));
        let (a, b) = (&lines[0], &lines[2]);
        // Up in the world is up on the page (smaller y), x to the right, equal scales.
        assert!(a[1].1 < a[0].1 && (a[1].0 - a[0].0).abs() < 1e-6);
        assert!(a[2].0 > a[0].0);
        let (w, h) = (a[2].0 - a[0].0, a[0].1 - a[1].1);
        assert!((h / w - 0.7 / 0.6).abs() < 0.01, "{w} {h}");
        // Side by side: the second panel lies wholly to the right of the first, same size.
        assert!(
            b.iter().map(|p| p.0).fold(f64::MAX, f64::min)
                > a.iter().map(|p| p.0).fold(f64::MIN, f64::max)
        );
        assert!(((b[2].0 - b[0].0) - w).abs() < 1e-6);
        assert!(!top_view_shows(&s));
        let flat = [Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.5, 0.6, 1.0)];
        assert!(top_view_shows(&[Series {
            label: "c",
            reference: &flat,
            flown: &flat
        }]));
    }
}
