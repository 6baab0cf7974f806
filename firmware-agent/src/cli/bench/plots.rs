//! The report's pictures (plotters, PNG): per table and suite, SR and SPL bars with their 95 %
//! interval whiskers, and decision-latency histograms on a log axis, one panel per row.
//!
//! Text needs a TrueType font: `INSTRUCTNAV_FONT`, else DejaVu Sans or Liberation Sans from the
//! usual system places (Debian's `fonts-dejavu-core`). Without one the report has no plots and
//! says why.

use super::report::{in_order, label as row_label, opt, RowStats};
use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Where a font is looked for when `INSTRUCTNAV_FONT` is unset.
const FONT_PLACES: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

const SR_COLOR: RGBColor = RGBColor(52, 101, 164);
const SPL_COLOR: RGBColor = RGBColor(230, 145, 56);
const WHISKER: RGBColor = RGBColor(30, 30, 30);

/// Registers the plots' font once; the error says where it looked.
fn font() -> Result<(), String> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let asked = std::env::var_os("INSTRUCTNAV_FONT").map(PathBuf::from);
        let places: Vec<PathBuf> = match &asked {
            Some(p) => vec![p.clone()],
            None => FONT_PLACES.iter().map(PathBuf::from).collect(),
        };
        for p in &places {
            let Ok(bytes) = std::fs::read(p) else {
                continue;
            };
            // plotters keeps fonts for the process' lifetime.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            return register_font("sans-serif", FontStyle::Normal, bytes)
                .map_err(|_| format!("{} is not a TrueType / OpenType font", p.display()));
        }
        Err(match asked {
            Some(p) => format!("INSTRUCTNAV_FONT={} cannot be read", p.display()),
            None => format!(
                "no font for the plots in {} (install fonts-dejavu-core or set INSTRUCTNAV_FONT)",
                FONT_PLACES.join(", ")
            ),
        })
    })
    .clone()
}

/// One picture of the report: its file name (in the report directory) and caption.
#[derive(Debug, Clone, PartialEq)]
pub struct Picture {
    pub file: String,
    pub caption: String,
}

/// Draws every picture of `stats` into `dir`; `Err` when no font can be had (nothing drawn).
pub fn draw_all(stats: &[RowStats], dir: &Path) -> Result<Vec<Picture>> {
    font().map_err(|e| anyhow::anyhow!(e))?;
    let mut out = Vec::new();
    for (table, suite) in in_order(stats, |s| (s.table.as_str(), s.suite.as_str())) {
        let rows: Vec<&RowStats> = stats
            .iter()
            .filter(|s| s.table == table && s.suite == suite)
            .collect();
        let file = format!("{table}-{suite}-sr-spl.png");
        bars(&rows, &format!("{table}: {suite}"), &dir.join(&file))?;
        out.push(Picture {
            file,
            caption: format!("{table}, {suite}: SR (Wilson 95 %) and SPL (bootstrap 95 %)"),
        });
        let timed: Vec<&RowStats> = rows
            .iter()
            .copied()
            .filter(|s| !s.latency_ms.is_empty())
            .collect();
        if !timed.is_empty() {
            let file = format!("{table}-{suite}-latency.png");
            latency(&timed, &dir.join(&file))?;
            out.push(Picture {
                file,
                caption: format!("{table}, {suite}: decision latency per row (log axis)"),
            });
        }
    }
    Ok(out)
}

/// Draws into an RGB buffer of `w` x `h` and writes it as PNG to `file`.
fn png_of(
    file: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<()>,
) -> Result<()> {
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        draw(&root)?;
        root.present().map_err(plot_err)?;
    }
    let f =
        std::fs::File::create(file).with_context(|| format!("cannot write {}", file.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .and_then(|mut wr| wr.write_image_data(&buf))
        .with_context(|| format!("cannot write {}", file.display()))
}

fn plot_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plot: {e:?}")
}

/// Horizontal SR and SPL bars, one pair per row, top to bottom in report order.
fn bars(rows: &[&RowStats], title: &str, file: &Path) -> Result<()> {
    let labels: Vec<String> = rows.iter().map(|s| row_label(s)).collect();
    let longest = labels.iter().map(|l| l.chars().count()).max().unwrap_or(4);
    let label_px = (longest as u32 * 7 + 16).clamp(80, 420);
    let n = rows.len();
    let (w, h) = (label_px + 560, 90 + 46 * n as u32);
    png_of(file, (w, h), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(label_px)
            .build_cartesian_2d(0f64..1f64, 0f64..n as f64)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(0)
            .x_desc("SR / SPL")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(plot_err)?;
        for (i, s) in rows.iter().enumerate() {
            // Row i from the top: SR in its upper half, SPL in its lower half.
            let top = (n - i) as f64;
            for (k, (v, lo, hi, color)) in [
                (s.sr, s.sr_lo, s.sr_hi, SR_COLOR),
                (s.spl, s.spl_lo, s.spl_hi, SPL_COLOR),
            ]
            .into_iter()
            .enumerate()
            {
                let y0 = top - 0.1 - 0.4 * (k + 1) as f64;
                let y1 = y0 + 0.36;
                let ym = (y0 + y1) / 2.0;
                chart
                    .draw_series([Rectangle::new([(0.0, y0), (v, y1)], color.filled())])
                    .map_err(plot_err)?;
                chart
                    .draw_series([
                        PathElement::new(vec![(lo, ym), (hi, ym)], WHISKER.stroke_width(2)),
                        PathElement::new(vec![(lo, y0 + 0.08), (lo, y1 - 0.08)], WHISKER),
                        PathElement::new(vec![(hi, y0 + 0.08), (hi, y1 - 0.08)], WHISKER),
                    ])
                    .map_err(plot_err)?;
            }
            let (px, py) = chart.backend_coord(&(0.0, top - 0.5));
            let style = TextStyle::from(("sans-serif", 13).into_font()).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Right,
                    plotters::style::text_anchor::VPos::Center,
                ),
            );
            root.draw(&Text::new(labels[i].clone(), (px - 8, py), style))
                .map_err(plot_err)?;
        }
        // The legend above the plot, right-aligned, where it hides no bar.
        let key = TextStyle::from(("sans-serif", 13).into_font());
        for (k, (name, color)) in [("SR", SR_COLOR), ("SPL", SPL_COLOR)]
            .into_iter()
            .enumerate()
        {
            let x = w as i32 - 130 + 60 * k as i32;
            root.draw(&Rectangle::new([(x, 14), (x + 14, 26)], color.filled()))
                .map_err(plot_err)?;
            root.draw(&Text::new(name, (x + 19, 13), key.clone()))
                .map_err(plot_err)?;
        }
        Ok(())
    })
}

/// Bins of `log10(ms)` shared by every panel: whole decades around all the latencies.
fn log_bins(rows: &[&RowStats], per_decade: usize) -> (f64, f64, usize) {
    let all = rows.iter().flat_map(|s| s.latency_ms.iter().copied());
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for ms in all.filter(|m| *m > 0.0) {
        lo = lo.min(ms.log10());
        hi = hi.max(ms.log10());
    }
    if !lo.is_finite() {
        return (-1.0, 1.0, 2 * per_decade);
    }
    let (lo, hi) = (lo.floor(), (hi.ceil()).max(lo.floor() + 1.0));
    (lo, hi, ((hi - lo) as usize) * per_decade)
}

/// Counts of `ms` in `bins` equal bins of `log10` over `[lo, hi]` (non-positive times in the
/// first bin).
fn histogram(ms: &[f64], (lo, hi, bins): (f64, f64, usize)) -> Vec<usize> {
    let mut counts = vec![0; bins];
    let width = (hi - lo) / bins as f64;
    for &m in ms {
        let x = if m > 0.0 { m.log10() } else { lo };
        let k = (((x - lo) / width).floor().max(0.0) as usize).min(bins - 1);
        counts[k] += 1;
    }
    counts
}

/// One histogram panel per row, on one log-ms axis.
fn latency(rows: &[&RowStats], file: &Path) -> Result<()> {
    let range = log_bins(rows, 8);
    let (lo, hi, bins) = range;
    let width = (hi - lo) / bins as f64;
    let (w, h) = (760u32, 40 + 170 * rows.len() as u32);
    png_of(file, (w, h), |root| {
        for (area, s) in root.split_evenly((rows.len(), 1)).iter().zip(rows) {
            let counts = histogram(&s.latency_ms, range);
            let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
            let title = format!(
                "{}: p50 {} ms, p95 {} ms, {} decisions",
                row_label(s),
                opt(s.latency_p50_ms, 1),
                opt(s.latency_p95_ms, 1),
                s.latency_ms.len()
            );
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 14))
                .margin(8)
                .margin_right(28)
                .x_label_area_size(28)
                .y_label_area_size(48)
                .build_cartesian_2d(lo..hi, 0f64..top * 1.1)
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels((hi - lo) as usize + 1)
                .x_label_formatter(&|v| format_ms(10f64.powf(*v)))
                .y_labels(5)
                .y_label_formatter(&|v| format!("{v:.0}"))
                .x_desc("decision latency")
                .y_desc("decisions")
                .label_style(("sans-serif", 11))
                .draw()
                .map_err(plot_err)?;
            chart
                .draw_series(
                    counts
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| **c > 0)
                        .map(|(k, &c)| {
                            let x0 = lo + k as f64 * width;
                            Rectangle::new(
                                [(x0, 0.0), (x0 + width * 0.92, c as f64)],
                                SR_COLOR.filled(),
                            )
                        }),
                )
                .map_err(plot_err)?;
        }
        Ok(())
    })
}

fn format_ms(ms: f64) -> String {
    if ms >= 1000.0 {
        format!("{:.0} s", ms / 1000.0)
    } else if ms >= 1.0 {
        format!("{ms:.0} ms")
    } else {
        format!("{ms} ms")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_bins_cover_every_latency_in_whole_decades() {
        let mut s = RowStats::empty("table5", "objnav-mini", "gemma");
        s.latency_ms = vec![0.04, 3.0, 250.0, 0.0];
        let rows = [&s];
        let (lo, hi, bins) = log_bins(&rows, 8);
        assert_eq!((lo, hi, bins), (-2.0, 3.0, 40));
        let counts = histogram(&s.latency_ms, (lo, hi, bins));
        assert_eq!(
            counts.iter().sum::<usize>(),
            4,
            "every decision counted once"
        );
        assert_eq!(counts[0], 1, "a zero time falls in the first bin");
        assert_eq!(format_ms(1000.0), "1 s");
        assert_eq!(format_ms(0.01), "0.01 ms");
    }
}
