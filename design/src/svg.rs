//! A small SVG plot writer (no dependencies): axes, ticks, grid, a legend beside the plot
//! (never over the data), reference lines and bands, annotated points, equal aspect for
//! s-plane plots, and panels stacked on one shared x axis (Bode magnitude over phase).

use std::fmt::Write;

/// How a series is drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Mark {
    /// A polyline.
    #[default]
    Line,
    /// Small filled dots (a root locus' branches, measured points).
    Dots,
    /// Crosses (open-loop poles).
    Cross,
    /// Open circles (open-loop zeros).
    Ring,
    /// Large filled dots (the chosen closed-loop poles).
    Big,
}

#[derive(Clone, Debug, Default)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub mark: Mark,
    /// Palette index (None: the series' position); series of one family share a colour and
    /// differ by `dashed`.
    pub color: Option<usize>,
    pub dashed: bool,
}

/// A shaded horizontal band (a settling band), with its legend text.
#[derive(Clone, Debug)]
pub struct Band {
    pub y0: f64,
    pub y1: f64,
    pub label: String,
}

/// A reference line with a label at its end (0 dB, -180 deg, a crossover frequency).
#[derive(Clone, Debug)]
pub struct RefLine {
    pub at: f64,
    pub label: String,
}

/// A point with its text (a margin, a crossover).
#[derive(Clone, Debug)]
pub struct Note {
    pub x: f64,
    pub y: f64,
    pub text: String,
}

#[derive(Clone, Debug, Default)]
pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub series: Vec<Series>,
    /// Axis ranges (None: the data's); what falls outside is clipped.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    /// One unit is as long on both axes (the s-plane).
    pub equal_aspect: bool,
    pub bands: Vec<Band>,
    pub hlines: Vec<RefLine>,
    pub vlines: Vec<RefLine>,
    pub notes: Vec<Note>,
}

/// A categorical palette of ten colours (Tableau 10): distinct on screen and in print.
const COLORS: [&str; 10] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
    "#bcbd22", "#7f7f7f",
];
const W: f64 = 980.0;
const H: f64 = 440.0;
const L: f64 = 80.0;
/// The legend's column, right of the plot area.
const LEGEND_W: f64 = 250.0;
const R: f64 = 20.0 + LEGEND_W;
const T: f64 = 40.0;
const B: f64 = 60.0;

fn nice_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 8.0)
        .unwrap_or(10.0 * mag);
    let mut v = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while v <= hi + 1e-9 * step {
        out.push(if v.abs() < 1e-12 * step { 0.0 } else { v });
        v += step;
    }
    out
}

fn esc(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

impl Plot {
    /// The plot as one SVG document.
    pub fn render(&self) -> String {
        let mut s = header(W, H);
        self.render_panel(&mut s, 0.0, 0);
        s.push_str("</svg>\n");
        s
    }

    fn finite(&self, (x, y): (f64, f64)) -> bool {
        x.is_finite() && y.is_finite() && (!self.log_x || x > 0.0)
    }

    /// Draws the panel with its top at `y_off`; `id` keeps its clip path apart.
    fn render_panel(&self, s: &mut String, y_off: f64, id: usize) {
        let fx = |x: f64| if self.log_x { x.log10() } else { x };
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let mut extend = |x: f64, y: f64| {
            x0 = x0.min(fx(x));
            x1 = x1.max(fx(x));
            y0 = y0.min(y);
            y1 = y1.max(y);
        };
        for ser in &self.series {
            for &p in ser.points.iter().filter(|p| self.finite(**p)) {
                extend(p.0, p.1);
            }
        }
        for b in &self.bands {
            if y0.is_finite() {
                y0 = y0.min(b.y0);
                y1 = y1.max(b.y1);
            }
        }
        if !(x0.is_finite() && y0.is_finite()) {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        let pad = (y1 - y0).max(1e-9) * 0.05;
        (y0, y1) = (y0 - pad, y1 + pad);
        if let Some((a, b)) = self.x_range {
            (x0, x1) = (fx(a), fx(b));
        }
        if let Some((a, b)) = self.y_range {
            (y0, y1) = (a, b);
        }
        let (pw, ph) = (W - L - R, H - T - B);
        if self.equal_aspect && !self.log_x {
            // The same units per pixel on both axes: widen the tighter range about its centre.
            let scale = (pw / (x1 - x0).max(1e-12)).min(ph / (y1 - y0).max(1e-12));
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            (x0, x1) = (cx - pw / scale / 2.0, cx + pw / scale / 2.0);
            (y0, y1) = (cy - ph / scale / 2.0, cy + ph / scale / 2.0);
        }
        let px = |x: f64| L + (fx(x) - x0) / (x1 - x0).max(1e-12) * pw;
        let py = |y: f64| y_off + H - B - (y - y0) / (y1 - y0).max(1e-12) * ph;
        let top = y_off + T;
        let bottom = y_off + H - B;
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle" font-size="15">{}</text>"#,
            L + pw / 2.0,
            y_off + 22.0,
            esc(&self.title)
        );
        let _ = writeln!(
            s,
            r#"<clipPath id="area{id}"><rect x="{L}" y="{top}" width="{pw}" height="{ph}"/></clipPath>"#
        );
        // Grid and ticks.
        let xt: Vec<f64> = if self.log_x {
            (x0.floor() as i32..=x1.ceil() as i32)
                .map(|e| 10f64.powi(e))
                .filter(|v| fx(*v) >= x0 - 1e-9 && fx(*v) <= x1 + 1e-9)
                .collect()
        } else {
            nice_ticks(x0, x1)
        };
        for x in xt {
            let xp = px(x);
            let _ = writeln!(
                s,
                r##"<line x1="{xp:.1}" y1="{top}" x2="{xp:.1}" y2="{bottom}" stroke="#ddd"/><text x="{xp:.1}" y="{}" text-anchor="middle">{}</text>"##,
                bottom + 16.0,
                fmt_tick(x)
            );
        }
        for y in nice_ticks(y0, y1) {
            let yp = py(y);
            let _ = writeln!(
                s,
                r##"<line x1="{L}" y1="{yp:.1}" x2="{}" y2="{yp:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##,
                L + pw,
                L - 6.0,
                yp + 4.0,
                fmt_tick(y)
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            L + pw / 2.0,
            bottom + 40.0,
            esc(&self.x_label)
        );
        let _ = writeln!(
            s,
            r#"<text transform="translate(18,{}) rotate(-90)" text-anchor="middle">{}</text>"#,
            top + ph / 2.0,
            esc(&self.y_label)
        );
        let _ = writeln!(s, r#"<g clip-path="url(#area{id})">"#);
        for b in &self.bands {
            let (ya, yb) = (py(b.y1), py(b.y0));
            let _ = writeln!(
                s,
                r##"<rect x="{L}" y="{ya:.1}" width="{pw}" height="{:.1}" fill="#000" fill-opacity="0.07"/>"##,
                (yb - ya).max(0.5)
            );
        }
        for h in &self.hlines {
            let yp = py(h.at);
            let _ = writeln!(
                s,
                r##"<line x1="{L}" y1="{yp:.1}" x2="{}" y2="{yp:.1}" stroke="#555" stroke-dasharray="5,4"/>"##,
                L + pw
            );
        }
        for v in &self.vlines {
            let xp = px(v.at);
            let _ = writeln!(
                s,
                r##"<line x1="{xp:.1}" y1="{top}" x2="{xp:.1}" y2="{bottom}" stroke="#555" stroke-dasharray="2,3"/>"##
            );
        }
        for (i, ser) in self.series.iter().enumerate() {
            let c = COLORS[ser.color.unwrap_or(i) % COLORS.len()];
            let ok: Vec<(f64, f64)> = ser
                .points
                .iter()
                .copied()
                .filter(|p| self.finite(*p))
                .collect();
            match ser.mark {
                Mark::Line => {
                    let mut d = String::new();
                    for (k, (x, y)) in ok.iter().enumerate() {
                        let _ = write!(
                            d,
                            "{}{:.1},{:.1} ",
                            if k == 0 { "M" } else { "L" },
                            px(*x),
                            py(*y)
                        );
                    }
                    let dash = if ser.dashed {
                        r#" stroke-dasharray="7,4""#
                    } else {
                        ""
                    };
                    let _ = writeln!(
                        s,
                        r#"<path d="{d}" fill="none" stroke="{c}" stroke-width="1.6"{dash}/>"#
                    );
                }
                m => {
                    for (x, y) in ok {
                        marker(s, m, px(x), py(y), c);
                    }
                }
            }
        }
        for n in &self.notes {
            let (xp, yp) = (px(n.x), py(n.y));
            let _ = writeln!(
                s,
                r##"<circle cx="{xp:.1}" cy="{yp:.1}" r="4" fill="none" stroke="#000" stroke-width="1.5"/>"##
            );
        }
        let _ = writeln!(s, "</g>");
        let _ = writeln!(
            s,
            r##"<rect x="{L}" y="{top}" width="{pw}" height="{ph}" fill="none" stroke="#333"/>"##
        );
        // Labels of the reference lines and notes, inside the frame but over the data.
        for h in &self.hlines {
            let yp = py(h.at);
            if yp >= top && yp <= bottom {
                let _ = writeln!(
                    s,
                    r##"<text x="{}" y="{:.1}" text-anchor="end" fill="#333">{}</text>"##,
                    L + pw - 4.0,
                    yp - 4.0,
                    esc(&h.label)
                );
            }
        }
        // A vertical line is tagged with a number (staggered: neighbours can be close); its
        // text is in the legend column under that number.
        let tagged: Vec<&RefLine> = self.vlines.iter().filter(|v| !v.label.is_empty()).collect();
        for (k, v) in tagged.iter().enumerate() {
            let xp = px(v.at);
            if xp >= L && xp <= L + pw {
                let _ = writeln!(
                    s,
                    r##"<text x="{:.1}" y="{:.1}" fill="#333" font-weight="bold">{}</text>"##,
                    xp + 3.0,
                    top + 13.0 + 13.0 * (k % 3) as f64,
                    k + 1
                );
            }
        }
        for n in &self.notes {
            let (xp, yp) = (px(n.x), py(n.y));
            if xp >= L && xp <= L + pw && yp >= top && yp <= bottom {
                let anchor = if xp > L + pw * 0.6 { "end" } else { "start" };
                let dx = if anchor == "end" { -8.0 } else { 8.0 };
                let _ = writeln!(
                    s,
                    r#"<text x="{:.1}" y="{:.1}" text-anchor="{anchor}">{}</text>"#,
                    xp + dx,
                    yp - 8.0,
                    esc(&n.text)
                );
            }
        }
        // The legend, in its own column.
        let lx = W - LEGEND_W + 10.0;
        let mut ly = top + 10.0;
        for (i, ser) in self.series.iter().enumerate() {
            let c = COLORS[ser.color.unwrap_or(i) % COLORS.len()];
            match ser.mark {
                Mark::Line => {
                    let dash = if ser.dashed {
                        r#" stroke-dasharray="7,4""#
                    } else {
                        ""
                    };
                    let _ = writeln!(
                        s,
                        r#"<line x1="{lx}" y1="{ly}" x2="{}" y2="{ly}" stroke="{c}" stroke-width="3"{dash}/>"#,
                        lx + 24.0
                    );
                }
                m => marker(s, m, lx + 12.0, ly, c),
            }
            ly = legend_text(s, lx + 30.0, ly, &ser.name);
        }
        for b in &self.bands {
            let _ = writeln!(
                s,
                r##"<rect x="{lx}" y="{}" width="24" height="10" fill="#000" fill-opacity="0.07"/>"##,
                ly - 5.0
            );
            ly = legend_text(s, lx + 30.0, ly, &b.label);
        }
        for (k, v) in tagged.iter().enumerate() {
            let _ = writeln!(
                s,
                r##"<text x="{lx}" y="{}" fill="#333" font-weight="bold">{}</text>"##,
                ly + 4.0,
                k + 1
            );
            ly = legend_text(s, lx + 30.0, ly, &v.label);
        }
    }
}

/// Legend text wrapped at about 30 characters; returns the next entry's y.
fn legend_text(s: &mut String, x: f64, y: f64, text: &str) -> f64 {
    let mut lines = vec![String::new()];
    for word in text.split(' ') {
        let cur = lines.last_mut().unwrap();
        if !cur.is_empty() && cur.len() + word.len() > 30 {
            lines.push(word.to_string());
        } else {
            if !cur.is_empty() {
                cur.push(' ');
            }
            cur.push_str(word);
        }
    }
    for (k, l) in lines.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"<text x="{x}" y="{}">{}</text>"#,
            y + 4.0 + 14.0 * k as f64,
            esc(l)
        );
    }
    y + 14.0 * lines.len() as f64 + 6.0
}

fn marker(s: &mut String, m: Mark, x: f64, y: f64, c: &str) {
    let _ = match m {
        Mark::Line | Mark::Dots => {
            writeln!(s, r#"<circle cx="{x:.1}" cy="{y:.1}" r="1.6" fill="{c}"/>"#)
        }
        Mark::Big => writeln!(
            s,
            r##"<circle cx="{x:.1}" cy="{y:.1}" r="4.5" fill="{c}" stroke="#000" stroke-width="0.8"/>"##
        ),
        Mark::Ring => writeln!(
            s,
            r#"<circle cx="{x:.1}" cy="{y:.1}" r="5" fill="none" stroke="{c}" stroke-width="2"/>"#
        ),
        Mark::Cross => writeln!(
            s,
            r#"<path d="M{:.1},{:.1} L{:.1},{:.1} M{:.1},{:.1} L{:.1},{:.1}" stroke="{c}" stroke-width="2.2"/>"#,
            x - 5.0,
            y - 5.0,
            x + 5.0,
            y + 5.0,
            x - 5.0,
            y + 5.0,
            x + 5.0,
            y - 5.0
        ),
    };
}

fn header(w: f64, h: f64) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    )
}

/// Panels stacked top to bottom in one SVG (each with its own y axis; give them one
/// `x_range` to share the x axis).
pub fn render_stacked(panels: &[Plot]) -> String {
    let mut s = header(W, H * panels.len() as f64);
    for (i, p) in panels.iter().enumerate() {
        p.render_panel(&mut s, H * i as f64, i);
    }
    s.push_str("</svg>\n");
    s
}

fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else if (v - v.round()).abs() < 1e-9 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The x and y pixel positions of the plotted dots.
    fn dots(svg: &str) -> Vec<(f64, f64)> {
        svg.lines()
            .filter(|l| l.starts_with("<circle") && l.contains(r#"r="1.6""#))
            .map(|l| {
                let num = |k: &str| -> f64 {
                    let a = l.find(k).unwrap() + k.len();
                    l[a..].split('"').next().unwrap().parse().unwrap()
                };
                (num("cx=\""), num("cy=\""))
            })
            .collect()
    }

    #[test]
    fn equal_aspect_gives_one_unit_the_same_length_on_both_axes() {
        let p = Plot {
            series: vec![Series {
                name: "square".into(),
                points: vec![(0.0, 0.0), (10.0, 0.0), (0.0, 1.0)],
                mark: Mark::Dots,
                ..Series::default()
            }],
            equal_aspect: true,
            ..Plot::default()
        };
        let d = dots(&p.render());
        let dx = (d[1].0 - d[0].0).abs() / 10.0;
        let dy = (d[2].1 - d[0].1).abs() / 1.0;
        assert!((dx - dy).abs() < 0.2, "x {dx} px/unit, y {dy} px/unit");
    }

    #[test]
    fn the_legend_is_beside_the_plot_and_eight_series_get_eight_colours() {
        let p = Plot {
            series: (0..8)
                .map(|i| Series {
                    name: format!("s{i}"),
                    points: vec![(0.0, i as f64), (1.0, i as f64)],
                    ..Series::default()
                })
                .collect(),
            ..Plot::default()
        };
        let svg = p.render();
        let strokes: std::collections::HashSet<&str> = svg
            .lines()
            .filter(|l| l.starts_with("<path"))
            .filter_map(|l| l.split("stroke=\"").nth(1)?.split('"').next())
            .collect();
        assert_eq!(strokes.len(), 8, "{strokes:?}");
        // Every legend entry's text starts right of the plot area.
        for line in svg
            .lines()
            .filter(|l| l.contains(">s") && l.starts_with("<text"))
        {
            let x: f64 = line
                .split("x=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
                .parse()
                .unwrap();
            assert!(x > W - R, "{line}");
        }
    }
}
