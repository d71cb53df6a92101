//! `fragflow hypergrid`: the paper's hypergrid figure — expected time to exit against the dimension for
//! SQL, decoupled SQL and the shortest path — as a CSV, a PNG and a table.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use fragflow::tabular::hypergrid::{decoupled_temperature, solve, HypergridResult, Solver, WIDTH};
use plotters::prelude::*;

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SolverArg {
    Reduced,
    Dense,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dimensions, inclusive: `2..9`, or a single `5`.
    #[arg(long, default_value = "2..9", value_parser = parse_dims)]
    dims: (usize, usize),
    /// Discount γ (the reference's figure uses 1; the paper's text says 0.99).
    #[arg(long, default_value_t = 1.0)]
    gamma: f64,
    /// SQL temperature; decoupled SQL uses τ / ln(2n).
    #[arg(long, default_value_t = 0.4)]
    tau: f64,
    /// Output directory for hypergrid.csv and hypergrid.png.
    #[arg(long, default_value = "runs/hypergrid")]
    out: PathBuf,
    /// The symmetry-reduced solver (default) or the dense one over all 4^n states.
    #[arg(long, value_enum, default_value = "reduced")]
    solver: SolverArg,
}

fn parse_dims(text: &str) -> Result<(usize, usize), String> {
    let (a, b) = match text.split_once("..") {
        Some((a, b)) => (a, b.trim_start_matches('=')),
        None => (text, text),
    };
    let parse = |s: &str| {
        s.trim()
            .parse::<usize>()
            .map_err(|_| format!("{text:?} is not N or A..B"))
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if a == 0 || b < a {
        return Err(format!("{text:?}: need 1 <= A <= B"));
    }
    Ok((a, b))
}

/// Rows of the output: (n, method, expected length, iterations, converged).
type Row = (usize, &'static str, f64, usize, bool);

pub fn run(args: Args) -> anyhow::Result<()> {
    let (lo, hi) = args.dims;
    let solver = match args.solver {
        SolverArg::Reduced => Solver::Reduced,
        SolverArg::Dense => Solver::Dense,
    };
    if solver == Solver::Dense && hi > 10 {
        bail!("the dense solver holds 4^n states; use --solver reduced for n > 10");
    }
    let start = std::time::Instant::now();
    let bar = super::output::progress_bar(2 * (hi - lo + 1) as u64, "solves");
    let mut rows: Vec<Row> = Vec::new();
    for n in lo..=hi {
        for (method, t) in [
            ("sql", args.tau),
            ("decoupled_sql", decoupled_temperature(args.tau, n)),
        ] {
            bar.set_message(format!("n = {n}, {method}"));
            let r: HypergridResult = solve(n, t, args.gamma, solver);
            rows.push((
                n,
                method,
                r.expected_length,
                r.iterations,
                r.converged && r.evaluation_converged,
            ));
            bar.inc(1);
        }
        rows.push((n, "shortest_path", ((WIDTH - 1) * n) as f64, 0, true));
    }
    bar.finish_and_clear();

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let csv_path = args.out.join("hypergrid.csv");
    let mut csv = csv::Writer::from_path(&csv_path)
        .with_context(|| format!("writing {}", csv_path.display()))?;
    csv.write_record(["n", "method", "expected_length", "iterations", "converged"])?;
    for (n, method, length, iterations, converged) in &rows {
        csv.write_record([
            n.to_string(),
            method.to_string(),
            format!("{length:.6}"),
            iterations.to_string(),
            converged.to_string(),
        ])?;
    }
    csv.flush()?;
    let png_path = args.out.join("hypergrid.png");
    plot(&rows, &png_path, args.gamma, args.tau)?;

    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "hypergrid, width {WIDTH}, γ = {}, τ = {} (decoupled: τ / ln 2n)",
        args.gamma, args.tau
    )?;
    writeln!(
        out,
        "{:>3}  {:>14} {:>6}  {:>14} {:>6}  {:>8}",
        "n", "SQL", "iters", "decoupled", "iters", "shortest"
    )?;
    for n in lo..=hi {
        let get = |m: &str| {
            rows.iter()
                .find(|r| r.0 == n && r.1 == m)
                .expect("every method is solved")
        };
        let (s, d, p) = (get("sql"), get("decoupled_sql"), get("shortest_path"));
        let mark = |r: &Row| if r.4 { " " } else { "*" };
        writeln!(
            out,
            "{n:>3}  {:>13.4}{} {:>6}  {:>13.4}{} {:>6}  {:>8}",
            s.2,
            mark(s),
            s.3,
            d.2,
            mark(d),
            d.3,
            p.2
        )?;
    }
    writeln!(out, "* not converged within the 10,000-iteration cap")?;
    writeln!(
        out,
        "wrote {} and {} in {:.1} s",
        csv_path.display(),
        png_path.display(),
        start.elapsed().as_secs_f64()
    )?;
    Ok(())
}

/// The paper's figure: expected length against n, y clipped to [0, 200].
fn plot(rows: &[Row], path: &Path, gamma: f64, tau: f64) -> anyhow::Result<()> {
    const Y_MAX: f64 = 200.0;
    let (lo, hi) = (
        rows.iter().map(|r| r.0).min().unwrap_or(1),
        rows.iter().map(|r| r.0).max().unwrap_or(1),
    );
    fragflow::study::plots::register_font(path)?;
    let root = BitMapBackend::new(path, (800, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Hypergrid: expected time to exit (γ = {gamma}, τ = {tau})"),
            ("sans-serif", 24),
        )
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(lo as f64 - 0.3..hi as f64 + 0.3, 0.0..Y_MAX)?;
    chart
        .configure_mesh()
        .x_desc("dimension n")
        .y_desc("expected episode length (clipped at 200; SQL at 200 did not converge)")
        .x_labels(hi - lo + 1)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .draw()?;
    // The shortest path first and thinner, so that decoupled SQL, which tracks it, stays visible.
    for (method, label, color, width) in [
        (
            "shortest_path",
            "shortest path 3n",
            RGBColor(120, 120, 120),
            4,
        ),
        ("sql", "SQL (τ)", RED, 2),
        ("decoupled_sql", "decoupled SQL (τ / ln 2n)", BLUE, 2),
    ] {
        let points: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.1 == method)
            .map(|r| (r.0 as f64, r.2.min(Y_MAX)))
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), color.stroke_width(width)))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(width))
            });
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, color.filled())))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()?;
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
