//! Plotting helpers shared by every figure: line plots with ±std bands, grouped bar charts,
//! grid pictures with arrows, and markdown/CSV tables. Every figure is written twice, as PNG
//! and SVG, from one drawing function.
//!
//! Fonts: plotters' `ab_glyph` backend draws text with the DejaVu Sans TTF committed under
//! `experiments/assets/` (licence beside it), registered once by [`register_font`], so figures
//! render on machines without fontconfig or system fonts.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Once;

/// The committed font (DejaVu Sans; see `assets/DejaVuSans-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// The family name figures use.
pub const FONT_FAMILY: &str = "sans-serif";

/// Registers the committed TTF as [`FONT_FAMILY`] (idempotent).
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT)
            .map_err(|_| "invalid font")
            .expect("the committed TTF is valid");
    });
}

/// A plotting failure, with the file it concerned.
#[derive(Debug, thiserror::Error)]
#[error("figure {path}: {detail}")]
pub struct PlotError {
    /// The output file.
    pub path: String,
    /// What went wrong.
    pub detail: String,
}

impl From<std::io::Error> for PlotError {
    /// The atomic writer's errors already start with the path they concern.
    fn from(e: std::io::Error) -> Self {
        let text = e.to_string();
        match text.split_once(": ") {
            Some((path, detail)) => Self {
                path: path.into(),
                detail: detail.into(),
            },
            None => Self {
                path: String::new(),
                detail: text,
            },
        }
    }
}

/// A colour-blind-friendly palette (Okabe–Ito), cycled by series index.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

/// Something drawable on any plotters backend.
pub trait Figure {
    /// Pixel size `(width, height)`.
    fn size(&self) -> (u32, u32);
    /// Draws onto `root`.
    ///
    /// # Errors
    /// A description of the backend failure.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Writes `fig` to `<stem>.png` and `<stem>.svg`, creating the directory; returns both paths.
///
/// # Errors
/// [`PlotError`] naming the file.
pub fn save(fig: &impl Figure, stem: &Path) -> Result<[PathBuf; 2], PlotError> {
    register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let fail = |p: &Path, detail: String| PlotError {
        path: p.display().to_string(),
        detail,
    };
    // Each file is drawn into a temporary file beside it and renamed over it (the one
    // atomic-write helper): a kill or a full disk never leaves a truncated figure.
    feint_io::write_atomic_via(&png, |tmp| {
        let root = BitMapBackend::new(tmp, fig.size()).into_drawing_area();
        fig.draw(&root).map_err(|e| fail(&png, e))?;
        root.present().map_err(|e| fail(&png, e.to_string()))
    })?;
    feint_io::write_atomic_via(&svg, |tmp| {
        let root = SVGBackend::new(tmp, fig.size()).into_drawing_area();
        fig.draw(&root).map_err(|e| fail(&svg, e))?;
        root.present().map_err(|e| fail(&svg, e.to_string()))
    })?;
    Ok([png, svg])
}

fn e2s<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// One line of a [`LinePlot`]: a mean with a ±std band.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// x values, increasing.
    pub x: Vec<f64>,
    /// Mean at each x.
    pub mean: Vec<f64>,
    /// Standard deviation at each x (the band is mean ± std); empty for no band.
    pub std: Vec<f64>,
    /// How the series is drawn.
    pub style: SeriesStyle,
    /// A text drawn beside each point (e.g. the attack that found a worst case); empty for
    /// none.
    pub point_labels: Vec<String>,
}

/// How a [`Series`] is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeriesStyle {
    /// A line through its points over its ±std band, in the palette colour of its position.
    Line,
    /// Large crosses at its points (no line, no band) in the colour of the series at index
    /// `like`: reference points that belong to that line.
    Markers {
        /// Index of the series whose colour the markers take.
        like: usize,
    },
}

/// A line plot: each series drawn as its mean line over a translucent ±std band.
#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot {
    /// Caption.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
        (l.min(v), h.max(v))
    });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

impl Figure for LinePlot {
    fn size(&self) -> (u32, u32) {
        (800, 500)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(e2s)?;
        let (x0, x1) = bounds(self.series.iter().flat_map(|s| s.x.iter().copied()));
        let (y0, y1) = bounds(self.series.iter().flat_map(|s| {
            s.mean.iter().enumerate().flat_map(move |(i, m)| {
                let d = s.std.get(i).copied().unwrap_or(0.0);
                [m - d, m + d]
            })
        }));
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT_FAMILY, 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .label_style((FONT_FAMILY, 14))
            .axis_desc_style((FONT_FAMILY, 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e2s)?;
        for (i, s) in self.series.iter().enumerate() {
            if let SeriesStyle::Markers { like } = s.style {
                let color = PALETTE[like % PALETTE.len()];
                chart
                    .draw_series(
                        s.x.iter()
                            .zip(&s.mean)
                            .map(|(x, m)| Cross::new((*x, *m), 7, color.stroke_width(3))),
                    )
                    .map_err(e2s)?
                    .label(&s.label)
                    .legend(move |(x, y)| Cross::new((x + 10, y), 5, color.stroke_width(3)));
                chart
                    .draw_series(s.x.iter().zip(&s.mean).zip(&s.point_labels).map(
                        |((x, m), text)| {
                            Text::new(text.clone(), (*x, *m), (FONT_FAMILY, 12).into_font())
                        },
                    ))
                    .map_err(e2s)?;
                continue;
            }
            let color = PALETTE[i % PALETTE.len()];
            if s.std.len() == s.mean.len() && !s.std.is_empty() {
                let upper =
                    s.x.iter()
                        .zip(&s.mean)
                        .zip(&s.std)
                        .map(|((x, m), d)| (*x, m + d));
                let lower =
                    s.x.iter()
                        .zip(&s.mean)
                        .zip(&s.std)
                        .rev()
                        .map(|((x, m), d)| (*x, m - d));
                let band: Vec<(f64, f64)> = upper.chain(lower).collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        band,
                        color.mix(0.18).filled(),
                    )))
                    .map_err(e2s)?;
            }
            chart
                .draw_series(LineSeries::new(
                    s.x.iter().copied().zip(s.mean.iter().copied()),
                    color.stroke_width(2),
                ))
                .map_err(e2s)?
                .label(&s.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
                });
            chart
                .draw_series(
                    s.x.iter()
                        .zip(&s.mean)
                        .map(|(x, m)| Circle::new((*x, *m), 3, color.filled())),
                )
                .map_err(e2s)?;
            chart
                .draw_series(
                    s.x.iter()
                        .zip(&s.mean)
                        .zip(&s.point_labels)
                        .map(|((x, m), text)| {
                            Text::new(text.clone(), (*x, *m), (FONT_FAMILY, 12).into_font())
                        }),
                )
                .map_err(e2s)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT_FAMILY, 14))
            .draw()
            .map_err(e2s)?;
        Ok(())
    }
}

/// A grouped bar chart with optional ±std whiskers: one group per category, one bar per series.
#[derive(Debug, Clone, PartialEq)]
pub struct BarChart {
    /// Caption.
    pub title: String,
    /// y-axis label.
    pub y_label: String,
    /// Category names (x axis).
    pub categories: Vec<String>,
    /// `(series label, value per category, std per category or empty)`.
    pub series: Vec<(String, Vec<f64>, Vec<f64>)>,
}

impl Figure for BarChart {
    fn size(&self) -> (u32, u32) {
        (900, 500)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(e2s)?;
        let n_cat = self.categories.len().max(1);
        let n_ser = self.series.len().max(1);
        let (mut y0, mut y1) = bounds(self.series.iter().flat_map(|(_, v, s)| {
            v.iter().enumerate().flat_map(move |(i, m)| {
                let d = s.get(i).copied().unwrap_or(0.0);
                [m - d, m + d]
            })
        }));
        y0 = y0.min(0.0);
        y1 = y1.max(0.0);
        let categories = self.categories.clone();
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (FONT_FAMILY, 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(65)
            .build_cartesian_2d(0.0..n_cat as f64, y0..y1)
            .map_err(e2s)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n_cat * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - x.floor() - 0.5).abs() < 1e-6 && i < categories.len() {
                    categories[i].clone()
                } else {
                    String::new()
                }
            })
            .y_desc(&self.y_label)
            .label_style((FONT_FAMILY, 14))
            .axis_desc_style((FONT_FAMILY, 16))
            .draw()
            .map_err(e2s)?;
        let width = 0.8 / n_ser as f64;
        for (j, (label, values, stds)) in self.series.iter().enumerate() {
            let color = PALETTE[j % PALETTE.len()];
            let x_of = |i: usize| i as f64 + 0.1 + width * j as f64;
            chart
                .draw_series(values.iter().enumerate().map(|(i, v)| {
                    Rectangle::new(
                        [(x_of(i), 0.0), (x_of(i) + width * 0.9, *v)],
                        color.filled(),
                    )
                }))
                .map_err(e2s)?
                .label(label)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled())
                });
            chart
                .draw_series(stds.iter().zip(values).enumerate().map(|(i, (d, v))| {
                    let xc = x_of(i) + width * 0.45;
                    PathElement::new(vec![(xc, v - d), (xc, v + d)], BLACK.stroke_width(1))
                }))
                .map_err(e2s)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT_FAMILY, 14))
            .draw()
            .map_err(e2s)?;
        Ok(())
    }
}

/// An arrow between two cells of a [`GridPanel`] (`(row, col)`), or a loop mark where
/// `from == to`.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrow {
    /// Start cell.
    pub from: (usize, usize),
    /// End cell.
    pub to: (usize, usize),
    /// Colour.
    pub color: RGBColor,
}

/// One panel of a grid figure: coloured cells, optional cell labels, arrows.
#[derive(Debug, Clone, PartialEq)]
pub struct GridPanel {
    /// Panel title.
    pub title: String,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Fill colour of each cell, row-major.
    pub colors: Vec<RGBColor>,
    /// Text inside each cell, row-major (empty for none).
    pub labels: Vec<String>,
    /// Arrows drawn over the cells.
    pub arrows: Vec<Arrow>,
    /// A caption under the grid (e.g. the value it proves).
    pub caption: String,
}

/// Grid panels side by side in rows of `columns`, with a title and a legend strip.
#[derive(Debug, Clone, PartialEq)]
pub struct GridFigure {
    /// Figure title.
    pub title: String,
    /// The panels.
    pub panels: Vec<GridPanel>,
    /// Panels per row.
    pub columns: usize,
    /// Legend entries: `(colour, text)`.
    pub legend: Vec<(RGBColor, String)>,
    /// Pixel size of one cell.
    pub cell: u32,
}

impl GridFigure {
    fn panel_size(&self) -> (u32, u32) {
        let w = self.panels.iter().map(|p| p.width).max().unwrap_or(1) as u32;
        let h = self.panels.iter().map(|p| p.height).max().unwrap_or(1) as u32;
        (w * self.cell + 40, h * self.cell + 80)
    }
}

impl Figure for GridFigure {
    fn size(&self) -> (u32, u32) {
        let (pw, ph) = self.panel_size();
        let rows = self.panels.len().div_ceil(self.columns.max(1)) as u32;
        let legend_rows = self.legend.len().div_ceil(3) as u32;
        (
            pw * self.columns as u32,
            50 + ph * rows + 30 * legend_rows + 10,
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(e2s)?;
        let (pw, ph) = self.panel_size();
        let (total_w, _) = self.size();
        root.draw(&Text::new(
            self.title.clone(),
            (14, 12),
            (FONT_FAMILY, 24).into_font(),
        ))
        .map_err(e2s)?;
        let k = self.cell as i32;
        for (i, p) in self.panels.iter().enumerate() {
            let ox = (i % self.columns) as i32 * pw as i32 + 20;
            let oy = 50 + (i / self.columns) as i32 * ph as i32;
            root.draw(&Text::new(
                p.title.clone(),
                (ox, oy),
                (FONT_FAMILY, 17).into_font(),
            ))
            .map_err(e2s)?;
            let gy = oy + 26;
            for r in 0..p.height {
                for c in 0..p.width {
                    let (x, y) = (ox + c as i32 * k, gy + r as i32 * k);
                    root.draw(&Rectangle::new(
                        [(x, y), (x + k, y + k)],
                        p.colors[r * p.width + c].filled(),
                    ))
                    .map_err(e2s)?;
                    root.draw(&Rectangle::new(
                        [(x, y), (x + k, y + k)],
                        RGBColor(120, 120, 120).stroke_width(1),
                    ))
                    .map_err(e2s)?;
                    let label = &p.labels[r * p.width + c];
                    if !label.is_empty() {
                        root.draw(&Text::new(
                            label.clone(),
                            (x + 4, y + 3),
                            (FONT_FAMILY, 13).into_font(),
                        ))
                        .map_err(e2s)?;
                    }
                }
            }
            // Arrows: parallel arrows between the same cells are offset so both stay visible.
            let mut seen: Vec<((usize, usize), (usize, usize))> = Vec::new();
            for a in &p.arrows {
                let dup = seen.iter().filter(|&&x| x == (a.from, a.to)).count() as i32;
                seen.push((a.from, a.to));
                let off = k / 12 + dup * (k / 10).max(3);
                let centre =
                    |(r, c): (usize, usize)| (ox + c as i32 * k + k / 2, gy + r as i32 * k + k / 2);
                let (x0, y0) = centre(a.from);
                let (x1, y1) = centre(a.to);
                let style = a.color.stroke_width(3);
                if a.from == a.to {
                    root.draw(&Circle::new((x0 + off, y0 + off), k / 5, style))
                        .map_err(e2s)?;
                    continue;
                }
                let (dx, dy) = ((x1 - x0) as f64, (y1 - y0) as f64);
                let len = (dx * dx + dy * dy).sqrt();
                let (ux, uy) = (dx / len, dy / len);
                let (nx, ny) = (-uy, ux);
                let shift = |x: i32, y: i32, t: f64| {
                    (
                        (x as f64 + ux * t + nx * off as f64) as i32,
                        (y as f64 + uy * t + ny * off as f64) as i32,
                    )
                };
                let start = shift(x0, y0, k as f64 * 0.18);
                let tip = shift(x1, y1, -(k as f64) * 0.18);
                root.draw(&PathElement::new(vec![start, tip], style))
                    .map_err(e2s)?;
                let h = k as f64 * 0.16;
                let left = (
                    (tip.0 as f64 - ux * h + nx * h * 0.6) as i32,
                    (tip.1 as f64 - uy * h + ny * h * 0.6) as i32,
                );
                let right = (
                    (tip.0 as f64 - ux * h - nx * h * 0.6) as i32,
                    (tip.1 as f64 - uy * h - ny * h * 0.6) as i32,
                );
                root.draw(&Polygon::new(vec![tip, left, right], a.color.filled()))
                    .map_err(e2s)?;
            }
            if !p.caption.is_empty() {
                let cy = gy + p.height as i32 * k + 8;
                for (j, line) in p.caption.lines().enumerate() {
                    root.draw(&Text::new(
                        line.to_string(),
                        (ox, cy + j as i32 * 17),
                        (FONT_FAMILY, 14).into_font(),
                    ))
                    .map_err(e2s)?;
                }
            }
        }
        let rows = self.panels.len().div_ceil(self.columns.max(1)) as i32;
        let ly = 50 + rows * ph as i32;
        let col_w = (total_w as i32 - 40) / 3;
        for (i, (color, text)) in self.legend.iter().enumerate() {
            let x = 20 + (i % 3) as i32 * col_w;
            let y = ly + (i / 3) as i32 * 30;
            root.draw(&Rectangle::new(
                [(x, y + 3), (x + 22, y + 17)],
                color.filled(),
            ))
            .map_err(e2s)?;
            root.draw(&Text::new(
                text.clone(),
                (x + 30, y + 2),
                (FONT_FAMILY, 15).into_font(),
            ))
            .map_err(e2s)?;
        }
        Ok(())
    }
}

/// A table rendered as GitHub markdown (`| a | b |`), cells used verbatim.
pub fn markdown_table(headers: &[&str], rows: &[Vec<String>]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "| {} |", headers.join(" | "));
    let _ = writeln!(
        out,
        "|{}|",
        headers.iter().map(|_| "---").collect::<Vec<_>>().join("|")
    );
    for r in rows {
        let _ = writeln!(out, "| {} |", r.join(" | "));
    }
    out
}

/// The same table as CSV (RFC 4180 quoting where needed; markdown bold markers stripped).
pub fn csv_table(headers: &[&str], rows: &[Vec<String>]) -> String {
    let quote = |s: &str| {
        let s = s.replace("**", "");
        if s.contains([',', '"', '\n']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s
        }
    };
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{}",
        headers
            .iter()
            .map(|h| quote(h))
            .collect::<Vec<_>>()
            .join(",")
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{}",
            r.iter().map(|c| quote(c)).collect::<Vec<_>>().join(",")
        );
    }
    out
}

/// `mean ± std` with `digits` decimals.
pub fn mean_std(mean: f64, std: f64, digits: usize) -> String {
    format!("{mean:.digits$} ± {std:.digits$}")
}

/// Writes `text` to `path` through the one atomic-write helper, [`feint_io::write_atomic`].
///
/// # Errors
/// I/O errors naming the path.
pub fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    feint_io::write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_render_markdown_and_csv() {
        let rows = vec![vec!["a,b".to_string(), "**1.0**".to_string()]];
        assert_eq!(
            markdown_table(&["x", "y"], &rows),
            "| x | y |\n|---|---|\n| a,b | **1.0** |\n"
        );
        assert_eq!(csv_table(&["x", "y"], &rows), "x,y\n\"a,b\",1.0\n");
        assert_eq!(mean_std(1.2345, 0.5, 2), "1.23 ± 0.50");
    }

    #[test]
    fn every_figure_kind_writes_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("feint-plot-{}", std::process::id()));
        let line = LinePlot {
            title: "Reward vs ε".into(),
            x_label: "ε".into(),
            y_label: "return".into(),
            series: vec![
                Series {
                    label: "two-stage".into(),
                    x: vec![0.0, 0.1, 0.2],
                    mean: vec![3.0, 2.0, 1.0],
                    std: vec![0.5, 0.4, 0.3],
                    style: SeriesStyle::Line,
                    point_labels: vec!["a".into(), "b".into(), "c".into()],
                },
                Series {
                    label: "reference point".into(),
                    x: vec![0.1],
                    mean: vec![1.5],
                    std: Vec::new(),
                    style: SeriesStyle::Markers { like: 0 },
                    point_labels: vec!["ref".into()],
                },
            ],
        };
        let bars = BarChart {
            title: "bars".into(),
            y_label: "y".into(),
            categories: vec!["a".into(), "b".into()],
            series: vec![("s".into(), vec![1.0, -2.0], vec![0.1, 0.2])],
        };
        let grid = GridFigure {
            title: "grid".into(),
            panels: vec![GridPanel {
                title: "p".into(),
                width: 2,
                height: 1,
                colors: vec![WHITE, RED],
                labels: vec!["S".into(), String::new()],
                arrows: vec![Arrow {
                    from: (0, 0),
                    to: (0, 1),
                    color: BLACK,
                }],
                caption: "V = 1".into(),
            }],
            columns: 1,
            legend: vec![(RED, "red".into())],
            cell: 40,
        };
        for (name, paths) in [
            ("line", save(&line, &dir.join("line")).unwrap()),
            ("bars", save(&bars, &dir.join("bars")).unwrap()),
            ("grid", save(&grid, &dir.join("grid")).unwrap()),
        ] {
            let png = std::fs::read(&paths[0]).unwrap();
            assert_eq!(&png[1..4], b"PNG", "{name}");
            let svg = std::fs::read_to_string(&paths[1]).unwrap();
            assert!(svg.contains("<svg") && svg.contains("</svg>"), "{name}");
        }
        let svg = std::fs::read_to_string(dir.join("line.svg")).unwrap();
        assert!(svg.contains("two-stage"), "legend text is drawn");
        std::fs::remove_dir_all(&dir).ok();
    }
}
