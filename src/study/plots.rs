//! The report's figures (plotters, PNG): curves (against trajectories sampled, or steps) with the
//! interquartile range shaded, and the distribution of the number of fragments.

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::report::Band;

/// Tableau's ten colours: distinct, and readable on white. Groups past the tenth reuse them dashed.
const COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// A plotting failure, as text (plotters' errors are generic over the backend).
#[derive(Debug, thiserror::Error)]
#[error("drawing {path}: {message}")]
pub struct PlotError {
    path: String,
    message: String,
}

fn plot_error(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> PlotError + '_ {
    move |e| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The font of every figure's text, embedded at build time (build.rs names it:
/// `FRAGFLOW_FONT_FILE`), so that a report draws the same wherever it is made.
static FONT: &[u8] = include_bytes!(env!("FRAGFLOW_FONT_FILE"));

/// Makes [`FONT`] plotters' `sans-serif` (once per process); every figure calls this before it
/// draws text, `path` being the figure's, for the error.
pub fn register_font(path: &Path) -> Result<(), PlotError> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    ok.then_some(()).ok_or_else(|| PlotError {
        path: path.display().to_string(),
        message: format!(
            "the embedded font ({}) is not a TrueType font plotters can read",
            env!("FRAGFLOW_FONT_FILE")
        ),
    })
}

/// Both figures' axes: f64 against f64 on a bitmap.
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The plot's size in pixels; the legend panel is added on its right.
const PLOT_SIZE: (u32, u32) = (900, 560);

/// How group `i` is drawn: its colour, solid for the first ten groups, dashed for the next ten, then
/// the same again: up to twenty groups, each has a look of its own.
#[derive(Clone, Copy)]
struct Look {
    color: RGBColor,
    dashed: bool,
}

impl Look {
    fn of(i: usize) -> Look {
        Look {
            color: COLORS[i % COLORS.len()],
            dashed: (i / COLORS.len()) % 2 == 1,
        }
    }

    fn line(self) -> ShapeStyle {
        self.color.stroke_width(2)
    }
}

/// A region of a report image.
type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;

/// The whole image (filled white), the part the chart is drawn on, and the legend panel on its right. The legend
/// goes beside the plot, never over it: a sweep's legend is as tall as the curves it would hide.
fn canvas<'b>(
    path: &'b Path,
    names: &[&str],
    err: &dyn Fn(&dyn std::fmt::Display) -> PlotError,
) -> Result<(Area<'b>, Area<'b>, Area<'b>), PlotError> {
    register_font(path)?;
    let legend_width = legend_width(names).map_err(|e| err(&e))?;
    let root =
        BitMapBackend::new(path, (PLOT_SIZE.0 + legend_width, PLOT_SIZE.1)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (plot, panel) = root.split_horizontally(PLOT_SIZE.0);
    Ok((root, plot, panel))
}

/// Every chart's frame on the plot area: the caption, margins and axis label areas.
fn frame<'a, 'b>(plot: &'a Area<'b>, title: &str) -> ChartBuilder<'a, 'b, BitMapBackend<'b>> {
    let mut builder = ChartBuilder::on(plot);
    builder
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(56)
        .y_label_area_size(64);
    builder
}

/// A group's line through `points`, solid or dashed as its look says.
fn draw_line<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    points: Vec<(f64, f64)>,
    look: Look,
    err: &dyn Fn(&dyn std::fmt::Display) -> PlotError,
) -> Result<(), PlotError> {
    if look.dashed {
        chart
            .draw_series(DashedLineSeries::new(points, 10, 6, look.line()))
            .map_err(|e| err(&e))?;
    } else {
        chart
            .draw_series(LineSeries::new(points, look.line()))
            .map_err(|e| err(&e))?;
    }
    Ok(())
}

/// The legend's text: its font, and where an entry's label starts (after its line sample).
const LEGEND_FONT: (&str, u32) = ("sans-serif", 14);
const LEGEND_TEXT_X: i32 = 34;
/// Blank kept right of the longest label.
const LEGEND_RIGHT_MARGIN: u32 = 16;

/// The legend panel's width: the longest label as the font draws it, after its line sample, and a
/// margin, so that the panel is as wide as its text and no wider.
fn legend_width(names: &[&str]) -> Result<u32, plotters::style::FontError> {
    let font = LEGEND_FONT.into_font();
    let mut widest = 0;
    for name in names {
        widest = widest.max(font.box_size(name)?.0);
    }
    Ok(LEGEND_TEXT_X as u32 + widest + LEGEND_RIGHT_MARGIN)
}

/// The legend in `panel`, one entry per group in order, then the PNG written.
fn legend_and_present(
    root: &Area<'_>,
    panel: &Area<'_>,
    names: &[&str],
    err: &dyn Fn(&dyn std::fmt::Display) -> PlotError,
) -> Result<(), PlotError> {
    for (i, name) in names.iter().enumerate() {
        let look = Look::of(i);
        let y = 48 + 22 * i as i32;
        let segments: &[(i32, i32)] = if look.dashed {
            &[(0, 10), (16, 26)]
        } else {
            &[(0, 26)]
        };
        for &(a, b) in segments {
            panel
                .draw(&PathElement::new(vec![(a, y), (b, y)], look.line()))
                .map_err(|e| err(&e))?;
        }
        panel
            .draw(&Text::new(
                name.to_string(),
                (LEGEND_TEXT_X, y - 7),
                LEGEND_FONT.into_font(),
            ))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

/// One line per group (the IQM) over its shaded interquartile range.
pub fn curves(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    groups: &[(&str, Band)],
) -> Result<(), PlotError> {
    let err = plot_error(path);
    // Steps where a metric is undefined (NaN) are left out of the line and the band.
    let groups: Vec<(&str, Band)> = groups
        .iter()
        .map(|(name, band)| {
            let finite = |p: &&(f64, f64, f64, f64)| {
                p.0.is_finite() && p.1.is_finite() && p.2.is_finite() && p.3.is_finite()
            };
            (*name, band.iter().filter(finite).copied().collect())
        })
        .collect();
    let points = groups.iter().flat_map(|(_, b)| b.iter());
    let x_max = points.clone().map(|p| p.0).fold(1.0, f64::max);
    let y_max = points
        .clone()
        .map(|p| p.3.max(p.1))
        .fold(f64::NEG_INFINITY, f64::max);
    let y_min = points.map(|p| p.2.min(p.1)).fold(f64::INFINITY, f64::min);
    let (y_min, y_max) = if y_min.is_finite() && y_max > y_min {
        let pad = 0.05 * (y_max - y_min);
        (y_min - pad, y_max + pad)
    } else {
        (0.0, 1.0)
    };
    let names: Vec<&str> = groups.iter().map(|(name, _)| *name).collect();
    let (root, plot, panel) = canvas(path, &names, &err)?;
    let mut chart = frame(&plot, title)
        .build_cartesian_2d(0.0..x_max, y_min..y_max)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        // Steps and trajectories read as counts; a reward axis keeps two decimals.
        .x_label_formatter(&|x| {
            if x_max > 10.0 {
                format!("{x:.0}")
            } else {
                format!("{x:.2}")
            }
        })
        .y_label_formatter(&|y| {
            // Counts read as counts; rewards keep two decimals.
            if y_max - y_min > 5.0 {
                format!("{y:.0}")
            } else {
                format!("{y:.2}")
            }
        })
        .draw()
        .map_err(|e| err(&e))?;
    for (i, (_, band)) in groups.iter().enumerate() {
        let look = Look::of(i);
        if band.is_empty() {
            continue;
        }
        let outline: Vec<(f64, f64)> = band
            .iter()
            .map(|p| (p.0, p.3))
            .chain(band.iter().rev().map(|p| (p.0, p.2)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(
                outline,
                look.color.mix(0.18).filled(),
            )))
            .map_err(|e| err(&e))?;
        draw_line(
            &mut chart,
            band.iter().map(|p| (p.0, p.1)).collect(),
            look,
            &err,
        )?;
    }
    legend_and_present(&root, &panel, &names, &err)
}

/// The fraction of molecules per number of fragments, one line per group (entry k of each group's
/// fractions: k fragments; entry 0 is left out).
pub fn fragment_counts(
    path: &Path,
    title: &str,
    groups: &[(&str, Vec<f64>)],
) -> Result<(), PlotError> {
    let groups: Vec<(&str, Vec<(f64, f64)>)> = groups
        .iter()
        .map(|(name, fractions)| {
            let points = fractions
                .iter()
                .enumerate()
                .skip(1)
                .map(|(k, &f)| (k as f64, f))
                .collect();
            (*name, points)
        })
        .collect();
    profiles(
        path,
        title,
        ("fragments per molecule", "fraction of sampled molecules"),
        &groups,
    )
}

/// Values over whole-number x (sizes, bins), one line with markers per group, y from 0; `axes`:
/// the x and y descriptions.
pub fn profiles(
    path: &Path,
    title: &str,
    axes: (&str, &str),
    groups: &[(&str, Vec<(f64, f64)>)],
) -> Result<(), PlotError> {
    let err = plot_error(path);
    let xs = groups.iter().flat_map(|(_, p)| p.iter().map(|p| p.0));
    let x_min = xs.clone().fold(f64::INFINITY, f64::min).min(1.0);
    let x_max = xs.fold(x_min + 1.0, f64::max);
    let y_max = groups
        .iter()
        .flat_map(|(_, p)| p.iter().map(|p| p.1))
        .fold(0.05, f64::max)
        * 1.08;
    let names: Vec<&str> = groups.iter().map(|(name, _)| *name).collect();
    let (root, plot, panel) = canvas(path, &names, &err)?;
    let mut chart = frame(&plot, title)
        .build_cartesian_2d(x_min - 0.5..x_max + 0.5, 0.0..y_max)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(axes.0)
        .y_desc(axes.1)
        .x_labels((x_max - x_min) as usize + 1)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .draw()
        .map_err(|e| err(&e))?;
    for (i, (_, points)) in groups.iter().enumerate() {
        let look = Look::of(i);
        draw_line(&mut chart, points.clone(), look, &err)?;
        chart
            .draw_series(
                points
                    .iter()
                    .map(|&p| Circle::new(p, 4, look.color.filled())),
            )
            .map_err(|e| err(&e))?;
    }
    legend_and_present(&root, &panel, &names, &err)
}

/// Points without lines, one colour per group; `axes`: the x and y descriptions. Both axes from 0.
pub fn scatter(
    path: &Path,
    title: &str,
    axes: (&str, &str),
    groups: &[(&str, Vec<(f64, f64)>)],
) -> Result<(), PlotError> {
    let err = plot_error(path);
    let max = |pick: fn(&(f64, f64)) -> f64| {
        groups
            .iter()
            .flat_map(|(_, p)| p.iter().map(pick))
            .filter(|v| v.is_finite())
            .fold(0.05, f64::max)
            * 1.05
    };
    let (x_max, y_max) = (max(|p| p.0), max(|p| p.1));
    let names: Vec<&str> = groups.iter().map(|(name, _)| *name).collect();
    let (root, plot, panel) = canvas(path, &names, &err)?;
    let mut chart = frame(&plot, title)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(axes.0)
        .y_desc(axes.1)
        .draw()
        .map_err(|e| err(&e))?;
    for (i, (_, points)) in groups.iter().enumerate() {
        let look = Look::of(i);
        chart
            .draw_series(
                points
                    .iter()
                    .filter(|p| p.0.is_finite() && p.1.is_finite())
                    .map(|&p| Circle::new(p, 4, look.color.filled())),
            )
            .map_err(|e| err(&e))?;
    }
    legend_and_present(&root, &panel, &names, &err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twenty_groups_have_twenty_looks() {
        let looks: Vec<(RGBColor, bool)> = (0..20)
            .map(|i| {
                let look = Look::of(i);
                (look.color, look.dashed)
            })
            .collect();
        for (i, a) in looks.iter().enumerate() {
            assert!(
                looks[..i].iter().all(|b| b != a),
                "group {i} repeats a look"
            );
        }
        assert!(!Look::of(9).dashed && Look::of(10).dashed);
    }

    #[test]
    fn the_figures_are_written_with_a_legend_panel() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curves.png");
        let band: Band = vec![(0.0, 0.5, 0.4, 0.6), (64.0, 0.6, 0.5, 0.7)];
        curves(
            &path,
            "t",
            "trajectories sampled",
            "y",
            &[("tb", band.clone()), ("decoupled-pcl", band)],
        )
        .unwrap();
        let (w, h) = image_size(&path);
        assert_eq!(h, PLOT_SIZE.1);
        // The plot, plus a panel just wide enough for "decoupled-pcl" after its line sample.
        let panel = w - PLOT_SIZE.0;
        let text = panel - LEGEND_TEXT_X as u32 - LEGEND_RIGHT_MARGIN;
        assert!(
            (70..=110).contains(&text),
            "{text} px for 13 characters at 14 px"
        );
        assert_eq!(panel, legend_width(&["tb", "decoupled-pcl"]).unwrap());
    }

    /// The panel follows the widest label as drawn, not the character count: 13 i's are narrower
    /// than 13 m's.
    #[test]
    fn the_legend_is_as_wide_as_its_widest_label() {
        register_font(Path::new("legend")).unwrap();
        let narrow = legend_width(&["iiiiiiiiiiiii"]).unwrap();
        let wide = legend_width(&["mmmmmmmmmmmmm"]).unwrap();
        assert!(narrow + 60 < wide, "{narrow} against {wide}");
        assert_eq!(legend_width(&["tb", "mmmmmmmmmmmmm"]).unwrap(), wide);
    }

    /// Width and height from the PNG's IHDR chunk.
    fn image_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).unwrap();
        let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
        (be(16), be(20))
    }
}
