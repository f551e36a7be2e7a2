//! PNG plots for the reports: one figure of stacked or tiled panels, each panel a set of line,
//! dashed-line or point series, with optional labelled points and reference lines.
//!
//! Every command that shows results to a person draws through this module, so the figures look
//! alike and the font is bundled (no system fontconfig or freetype is needed: `plotters` runs with
//! its `ab_glyph` backend and the DejaVu Sans font in `xtask/assets/`).
//!
//! Units: plots are where SI values meet people, so callers convert before plotting (mm, bar,
//! L/min) and say so in the axis label.

use std::path::Path;
use std::sync::Once;

use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

/// The bundled font, registered once as the "sans-serif" family.
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register() {
    REGISTER.call_once(|| {
        // The font is bundled and valid; a failure here would be a build defect.
        if register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            eprintln!("warning: could not register the bundled plot font");
        }
    });
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// A solid line through the points, in order.
    Line,
    /// A dashed line (references, limits).
    Dashed,
    /// Unconnected dots.
    Points,
}

/// One named data series of a panel.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text; empty for no legend entry.
    pub label: String,
    /// The (x, y) points, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// How to draw it.
    pub style: Style,
    /// Palette index; `None` picks the series' position in the panel.
    pub color: Option<usize>,
}

impl Series {
    /// A solid line.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            style: Style::Line,
            color: None,
        }
    }

    /// A dashed line.
    pub fn dashed(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            style: Style::Dashed,
            color: None,
        }
    }

    /// Unconnected points.
    pub fn points(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            style: Style::Points,
            color: None,
        }
    }

    /// The same series drawn in palette colour `index`.
    #[must_use]
    pub fn with_color(mut self, index: usize) -> Self {
        self.color = Some(index);
        self
    }
}

/// One chart: axes, title and series.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// Label of the horizontal axis (with its unit).
    pub x_label: String,
    /// Label of the vertical axis (with its unit).
    pub y_label: String,
    /// The data.
    pub series: Vec<Series>,
    /// Text placed at data coordinates (for example parameter names on a Morris plot).
    pub annotations: Vec<(f64, f64, String)>,
    /// Draw with equal scale on both axes (paths in the XZ plane).
    pub equal_aspect: bool,
    /// Fixed axis ranges; `None` fits the data with a small margin.
    pub x_range: Option<(f64, f64)>,
    /// Fixed vertical range; `None` fits the data with a small margin.
    pub y_range: Option<(f64, f64)>,
}

impl Panel {
    /// A panel with a title and axis labels and no data yet.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            ..Self::default()
        }
    }

    /// Adds a series.
    #[must_use]
    pub fn with(mut self, series: Series) -> Self {
        self.series.push(series);
        self
    }
}

/// The colours, in order of use.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

fn finite_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    (lo <= hi).then_some((lo, hi))
}

fn padded((lo, hi): (f64, f64)) -> (f64, f64) {
    let span = hi - lo;
    let pad = if span > 0.0 {
        0.05 * span
    } else {
        0.5 * lo.abs().max(1e-9)
    };
    (lo - pad, hi + pad)
}

fn ranges(panel: &Panel, width: u32, height: u32) -> ((f64, f64), (f64, f64)) {
    let xs = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0));
    let ys = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1));
    let ax = panel.annotations.iter().map(|a| a.0);
    let ay = panel.annotations.iter().map(|a| a.1);
    let mut x = panel
        .x_range
        .unwrap_or_else(|| padded(finite_range(xs.chain(ax)).unwrap_or((0.0, 1.0))));
    let mut y = panel
        .y_range
        .unwrap_or_else(|| padded(finite_range(ys.chain(ay)).unwrap_or((0.0, 1.0))));
    if panel.equal_aspect {
        // Widen the shorter span so that one unit is as long on both axes.
        let plot_w = f64::from(width.saturating_sub(90).max(1));
        let plot_h = f64::from(height.saturating_sub(80).max(1));
        let per_px = ((x.1 - x.0) / plot_w).max((y.1 - y.0) / plot_h);
        let (cx, cy) = (0.5 * (x.0 + x.1), 0.5 * (y.0 + y.1));
        x = (cx - 0.5 * per_px * plot_w, cx + 0.5 * per_px * plot_w);
        y = (cy - 0.5 * per_px * plot_h, cy + 0.5 * per_px * plot_h);
    }
    (x, y)
}

/// A tick label with at most four significant decimals and no trailing zeros ("50", "0.25",
/// "1.5e-4"), so integer ticks do not read "50.0". A value below a billionth of the axis `span`
/// is a rounding artefact of the tick placement and reads "0".
fn tick_label(v: f64, span: f64) -> String {
    let a = v.abs();
    if a <= 1e-9 * span.abs() {
        return "0".to_owned();
    }
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let text = format!("{v:.4}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" {
        "0".to_owned()
    } else {
        text.to_owned()
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    panel: &Panel,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    let ((x0, x1), (y0, y1)) = ranges(panel, w, h);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| anyhow::anyhow!("building chart '{}': {e}", panel.title))?;
    chart
        .configure_mesh()
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .light_line_style(RGBColor(235, 235, 235))
        .x_label_formatter(&|v| tick_label(*v, x1 - x0))
        .y_label_formatter(&|v| tick_label(*v, y1 - y0))
        .draw()
        .map_err(|e| anyhow::anyhow!("drawing axes of '{}': {e}", panel.title))?;

    let mut any_label = false;
    for (i, s) in panel.series.iter().enumerate() {
        let color = PALETTE[s.color.unwrap_or(i) % PALETTE.len()];
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        // A thick polyline is drawn with mitred joins, which shoot far out of the chart where a
        // dense, noisy series reverses sharply: solid lines are drawn as separate two-point
        // segments (no joins), and long dashed lines one pixel wide.
        let width = if pts.len() > 300 { 1 } else { 2 };
        let drawn = match s.style {
            Style::Line => chart.draw_series(
                pts.windows(2)
                    .map(|w| PathElement::new(vec![w[0], w[1]], color.stroke_width(2))),
            ),
            Style::Dashed => {
                chart.draw_series(DashedLineSeries::new(pts, 6, 4, color.stroke_width(width)))
            }
            Style::Points => {
                chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, color.filled())))
            }
        }
        .map_err(|e| anyhow::anyhow!("drawing series '{}': {e}", s.label))?;
        if !s.label.is_empty() {
            any_label = true;
            let style = s.style;
            drawn.label(s.label.clone()).legend(move |(x, y)| {
                // The legend mark looks like the series: solid, two dashes, or a dot.
                let stroke = color.stroke_width(3);
                // One element type for every style: two strokes and a dot, hidden as needed.
                let hidden = color.mix(0.0).stroke_width(0);
                let (first, second, dot) = match style {
                    Style::Line => ((0, 10), (9, 18), hidden),
                    Style::Dashed => ((0, 7), (11, 18), hidden),
                    Style::Points => ((9, 9), (9, 9), color.filled()),
                };
                let line = if style == Style::Points {
                    hidden
                } else {
                    stroke
                };
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(first.0, 0), (first.1, 0)], line)
                    + PathElement::new(vec![(second.0, 0), (second.1, 0)], line)
                    + Circle::new((9, 0), 3, dot)
            });
        }
    }
    for (x, y, text) in &panel.annotations {
        chart
            .draw_series(std::iter::once(Text::new(
                text.clone(),
                (*x, *y),
                ("sans-serif", 14),
            )))
            .map_err(|e| anyhow::anyhow!("drawing annotation '{text}': {e}"))?;
    }
    if any_label {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| anyhow::anyhow!("drawing legend of '{}': {e}", panel.title))?;
    }
    Ok(())
}

/// Draws `panels` into one PNG at `path`, tiled in `columns` columns, each panel
/// `panel_size` pixels (width, height).
pub fn save_png(
    path: &Path,
    panels: &[Panel],
    columns: usize,
    panel_size: (u32, u32),
) -> Result<()> {
    if panels.is_empty() {
        bail!("no panels to draw into {}", path.display());
    }
    register();
    let columns = columns.clamp(1, panels.len());
    let rows = panels.len().div_ceil(columns);
    let cols_u32 = u32::try_from(columns).context("too many columns")?;
    let rows_u32 = u32::try_from(rows).context("too many rows")?;
    let size = (panel_size.0 * cols_u32, panel_size.1 * rows_u32);
    // Drawn under the partial name and renamed when complete (crate::output).
    crate::output::with_partial(path, |partial| {
        let root = BitMapBackend::new(partial, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| anyhow::anyhow!("clearing {}: {e}", partial.display()))?;
        let areas = root.split_evenly((rows, columns));
        for (area, panel) in areas.iter().zip(panels) {
            draw_panel(area, panel)?;
        }
        root.present()
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", partial.display()))
    })
}

/// One heat map: a grid of cells, each with a colour and an optional short text.
#[derive(Debug, Clone)]
pub struct Heatmap {
    /// Title above the grid.
    pub title: String,
    /// Row labels, top to bottom.
    pub rows: Vec<String>,
    /// Column labels, left to right.
    pub columns: Vec<String>,
    /// Cell colours (RGB), `cells[row][column]`; `None` draws an empty (grey) cell.
    pub cells: Vec<Vec<Option<(u8, u8, u8)>>>,
    /// Cell texts, `texts[row][column]` (empty: none).
    pub texts: Vec<Vec<String>>,
    /// The legend: colour and meaning.
    pub legend: Vec<((u8, u8, u8), String)>,
}

/// Draws `maps` side by side into one PNG at `path`, each cell `cell` pixels (width, height),
/// with `label_width` pixels for the row labels.
pub fn save_heatmaps(
    path: &Path,
    maps: &[Heatmap],
    cell: (u32, u32),
    label_width: u32,
) -> Result<()> {
    let Some(first) = maps.first() else {
        bail!("no heat map to draw into {}", path.display());
    };
    register();
    let rows = u32::try_from(first.rows.len()).context("too many rows")?;
    let cols: u32 = maps
        .iter()
        .map(|m| u32::try_from(m.columns.len()).unwrap_or(u32::MAX))
        .max()
        .unwrap_or(1);
    let header = 150;
    let legend = 30 * u32::try_from(first.legend.len().max(1)).unwrap_or(1) + 20;
    let map_width = label_width + cols * cell.0 + 30;
    let count = u32::try_from(maps.len()).context("too many maps")?;
    let size = (map_width * count, header + rows * cell.1 + legend);
    crate::output::with_partial(path, |partial| {
        let root = BitMapBackend::new(partial, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| anyhow::anyhow!("clearing {}: {e}", partial.display()))?;
        let err =
            |e: DrawingAreaErrorKind<_>| anyhow::anyhow!("drawing {}: {e}", partial.display());
        for (m, map) in maps.iter().enumerate() {
            let x0 = i32::try_from(map_width * u32::try_from(m).unwrap_or(0)).unwrap_or(0);
            let (cw, ch) = (i32::try_from(cell.0)?, i32::try_from(cell.1)?);
            let lw = i32::try_from(label_width)?;
            let top = i32::try_from(header)?;
            root.draw(&Text::new(
                map.title.clone(),
                (x0 + 10, 10),
                ("sans-serif", 18),
            ))
            .map_err(err)?;
            for (j, label) in map.columns.iter().enumerate() {
                let x = x0 + lw + i32::try_from(j)? * cw + cw / 2;
                let style = TextStyle::from(("sans-serif", 13).into_font())
                    .transform(FontTransform::Rotate270);
                root.draw(&Text::new(label.clone(), (x - 7, top - 6), style))
                    .map_err(err)?;
            }
            for (i, label) in map.rows.iter().enumerate() {
                let y = top + i32::try_from(i)? * ch;
                root.draw(&Text::new(
                    label.clone(),
                    (x0 + 6, y + ch / 4),
                    ("sans-serif", 12),
                ))
                .map_err(err)?;
                for j in 0..map.columns.len() {
                    let x = x0 + lw + i32::try_from(j)? * cw;
                    let (r, g, b) = map
                        .cells
                        .get(i)
                        .and_then(|row| row.get(j).copied().flatten())
                        .unwrap_or((220, 220, 220));
                    root.draw(&Rectangle::new(
                        [(x + 1, y + 1), (x + cw - 1, y + ch - 1)],
                        RGBColor(r, g, b).filled(),
                    ))
                    .map_err(err)?;
                    if let Some(text) = map.texts.get(i).and_then(|row| row.get(j))
                        && !text.is_empty()
                    {
                        root.draw(&Text::new(
                            text.clone(),
                            (x + 3, y + ch / 4),
                            ("sans-serif", 11),
                        ))
                        .map_err(err)?;
                    }
                }
            }
            let ly = top + i32::try_from(rows)? * ch + 10;
            for (k, ((r, g, b), text)) in map.legend.iter().enumerate() {
                let y = ly + 30 * i32::try_from(k)?;
                root.draw(&Rectangle::new(
                    [(x0 + 10, y), (x0 + 30, y + 20)],
                    RGBColor(*r, *g, *b).filled(),
                ))
                .map_err(err)?;
                root.draw(&Text::new(
                    text.clone(),
                    (x0 + 40, y + 3),
                    ("sans-serif", 13),
                ))
                .map_err(err)?;
            }
        }
        root.present()
            .map_err(|e| anyhow::anyhow!("writing {}: {e}", partial.display()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_png_with_every_style() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let path = dir.join("p.png");
        let sine: Vec<(f64, f64)> = (0..100)
            .map(|i| (f64::from(i) * 0.1, (f64::from(i) * 0.1).sin()))
            .collect();
        let mut panel = Panel::new("sine", "t [s]", "y [-]")
            .with(Series::line("sin", sine.clone()))
            .with(Series::dashed(
                "ref",
                sine.iter().map(|p| (p.0, 0.5)).collect(),
            ))
            .with(Series::points("", vec![(1.0, 0.2), (f64::NAN, 1.0)]));
        panel.annotations.push((2.0, 0.0, "label".into()));
        let mut square = Panel::new("square", "x [m]", "z [m]")
            .with(Series::line("", vec![(0.0, 0.0), (1.0, 0.0), (1.0, 0.5)]));
        square.equal_aspect = true;
        save_png(&path, &[panel, square], 2, (400, 300))?;
        let bytes = std::fs::read(&path)?;
        assert!(bytes.len() > 1000, "png too small: {} bytes", bytes.len());
        assert_eq!(&bytes[1..4], b"PNG");
        if std::env::var_os("KEEP_PLOT").is_none() {
            std::fs::remove_dir_all(&dir)?;
        }
        Ok(())
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(50.0, 100.0), "50");
        assert_eq!(tick_label(0.25, 1.0), "0.25");
        assert_eq!(tick_label(-0.0, 1.0), "0");
        assert_eq!(tick_label(-2.2e-16, 2.0), "0");
        assert_eq!(tick_label(1.5e-4, 1e-3), "1.5e-4");
        assert_eq!(tick_label(2.0e6, 1e7), "2.0e6");
    }

    #[test]
    fn empty_figure_is_an_error() {
        assert!(save_png(Path::new("/nonexistent/x.png"), &[], 1, (100, 100)).is_err());
    }
}
