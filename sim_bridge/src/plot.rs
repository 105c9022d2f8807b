//! PNG plots from evaluation traces: trajectories on the world map (thesis Figs 4.3, 4.4) and
//! a learned policy's commands next to the expert's in the same states (Tables 1 and 2).
//! Episode layouts are rebuilt from (seed, episode index), exactly as the run drew them.

use std::path::Path;

use plotters::prelude::*;

use crate::server::TraceStep;
use crate::sim::{Sim, SimConfig};
use crate::world::{OccupancyGrid, WorldSpec};

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("plotting {path}: {message}")]
    Draw { path: String, message: String },
    #[error(transparent)]
    Sim(#[from] crate::sim::SimError),
}

fn draw_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw { path: path.display().to_string(), message: e.to_string() }
}

/// Register a TrueType font for labels (plotters draws no text without one). Tries the
/// usual system locations; without a font, plots are drawn without text.
pub fn register_font() -> bool {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ONCE.get_or_init(|| {
        for p in ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "/usr/share/fonts/TTF/DejaVuSans.ttf", "/usr/share/fonts/dejavu/DejaVuSans.ttf"] {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

const COLORS: [RGBColor; 5] = [RGBColor(20, 110, 220), RGBColor(230, 120, 20), RGBColor(40, 160, 60), RGBColor(160, 40, 170), RGBColor(120, 120, 120)];

/// One panel per episode: obstacles, start (green), goal (red, with heading), and each
/// labelled trace's path.
pub fn trajectories(spec: &WorldSpec, cfg: SimConfig, episodes: &[u64], traces: &[(String, Vec<TraceStep>)], out: &Path) -> Result<(), PlotError> {
    let text = register_font();
    let cols = episodes.len().clamp(1, 3);
    let rows = episodes.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(out, (520 * cols as u32, 480 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err(out))?;
    let panels = root.split_evenly((rows, cols));
    let mut sim = Sim::new(spec.clone(), cfg);
    for (panel, &ep) in panels.iter().zip(episodes) {
        sim.reset(ep)?;
        let (lo, hi) = sim.world.bounds;
        let mut b = ChartBuilder::on(panel);
        b.margin(10);
        if text {
            b.caption(format!("{} episode {ep}", spec.name), ("sans-serif", 18)).x_label_area_size(25).y_label_area_size(30);
        }
        let mut chart = b.build_cartesian_2d(lo.x..hi.x, lo.y..hi.y).map_err(draw_err(out))?;
        if text {
            chart.configure_mesh().disable_mesh().draw().map_err(draw_err(out))?;
        }
        if let Some(m) = &sim.world.map {
            for row in 0..m.height {
                for col in 0..m.width {
                    if m.occupied[row * m.width + col] {
                        let x0 = m.origin.x + col as f64 * m.resolution;
                        let y0 = m.origin.y + row as f64 * m.resolution;
                        chart.draw_series(std::iter::once(Rectangle::new([(x0, y0), (x0 + m.resolution, y0 + m.resolution)], BLACK.mix(0.6).filled()))).map_err(draw_err(out))?;
                    }
                }
            }
        }
        for poly in &sim.world.polygons {
            let pts: Vec<(f64, f64)> = poly.points.iter().map(|p| (p.x, p.y)).collect();
            chart.draw_series(std::iter::once(Polygon::new(pts, BLACK.mix(0.45).filled()))).map_err(draw_err(out))?;
        }
        for c in &sim.world.circles {
            let n = 24;
            let pts: Vec<(f64, f64)> = (0..n).map(|k| {
                let a = k as f64 / n as f64 * std::f64::consts::TAU;
                (c.c.x + c.r * a.cos(), c.c.y + c.r * a.sin())
            }).collect();
            chart.draw_series(std::iter::once(Polygon::new(pts, BLACK.mix(0.45).filled()))).map_err(draw_err(out))?;
        }
        for (k, (label, trace)) in traces.iter().enumerate() {
            let path: Vec<(f64, f64)> = trace.iter().filter(|t| t.episode == ep).map(|t| (t.x, t.y)).collect();
            let color = COLORS[k % COLORS.len()];
            let s = chart.draw_series(LineSeries::new(path, color.stroke_width(2))).map_err(draw_err(out))?;
            if text {
                s.label(label.clone()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            }
        }
        let (s, g) = (sim.start, sim.goal);
        chart.draw_series(std::iter::once(Circle::new((s.x, s.y), 6, GREEN.filled()))).map_err(draw_err(out))?;
        chart.draw_series(std::iter::once(Circle::new((g.0, g.1), 6, RED.filled()))).map_err(draw_err(out))?;
        let tip = (g.0 + 0.35 * g.2.cos(), g.1 + 0.35 * g.2.sin());
        chart.draw_series(std::iter::once(PathElement::new(vec![(g.0, g.1), tip], RED.stroke_width(2)))).map_err(draw_err(out))?;
        if text && !traces.is_empty() {
            chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(draw_err(out))?;
        }
    }
    root.present().map_err(draw_err(out))?;
    Ok(())
}

/// What the route picture shows of one episode: the runtime's subgoals (odom frame = world
/// frame in simulation) and plans, the simulator's trace, and the prior map if one was used.
pub struct RouteEpisode<'a> {
    pub label: &'a str,
    pub episode: u64,
    pub outcome: &'a str,
    pub goal: [f64; 3],
    pub trace: &'a [TraceStep],
    pub subgoals: &'a [e2enav_msgs::files::SubgoalLine],
    pub plans: &'a [e2enav_msgs::files::PlanLine],
    pub prior: Option<&'a OccupancyGrid>,
}

/// The route layer at work on one episode: the world (this episode's layout, grey) and the
/// prior map's cells (blue, over it), every plan the planner delivered (the newest bold), the subgoals fed to the
/// policy, and the driven path.
pub fn route(spec: &WorldSpec, cfg: SimConfig, ep: &RouteEpisode, out: &Path) -> Result<(), PlotError> {
    let text = register_font();
    let mut sim = Sim::new(spec.clone(), cfg);
    sim.reset(ep.episode)?;
    let (lo, hi) = sim.world.bounds;
    let (w, h) = (hi.x - lo.x, hi.y - lo.y);
    let width = 1100u32;
    let height = ((width as f64 - 60.0) * h / w + 90.0).clamp(260.0, 1400.0) as u32;
    let root = BitMapBackend::new(out, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err(out))?;
    let mut b = ChartBuilder::on(&root);
    b.margin(10);
    if text {
        b.caption(format!("{} on {}, episode {}: {}", ep.label, spec.name, ep.episode, ep.outcome), ("sans-serif", 18)).x_label_area_size(25).y_label_area_size(35);
    }
    let mut chart = b.build_cartesian_2d(lo.x..hi.x, lo.y..hi.y).map_err(draw_err(out))?;
    if text {
        chart.configure_mesh().disable_mesh().draw().map_err(draw_err(out))?;
    }
    fn cells(m: &OccupancyGrid, color: RGBAColor) -> impl Iterator<Item = Rectangle<(f64, f64)>> + '_ {
        (0..m.width * m.height).filter(|&i| m.occupied[i]).map(move |i| {
            let (x0, y0) = (m.origin.x + (i % m.width) as f64 * m.resolution, m.origin.y + (i / m.width) as f64 * m.resolution);
            Rectangle::new([(x0, y0), (x0 + m.resolution, y0 + m.resolution)], color.filled())
        })
    }
    if let Some(m) = &sim.world.map {
        chart.draw_series(cells(m, BLACK.mix(0.6))).map_err(draw_err(out))?;
    }
    for poly in &sim.world.polygons {
        let pts: Vec<(f64, f64)> = poly.points.iter().map(|p| (p.x, p.y)).collect();
        chart.draw_series(std::iter::once(Polygon::new(pts, BLACK.mix(0.5).filled()))).map_err(draw_err(out))?;
    }
    for c in &sim.world.circles {
        let pts: Vec<(f64, f64)> = (0..24).map(|k| (k as f64 / 24.0 * std::f64::consts::TAU).sin_cos()).map(|(s, co)| (c.c.x + c.r * co, c.c.y + c.r * s)).collect();
        chart.draw_series(std::iter::once(Polygon::new(pts, BLACK.mix(0.5).filled()))).map_err(draw_err(out))?;
    }
    // The prior map over the ground truth, translucent: obstacles it lacks stay grey.
    if let Some(m) = ep.prior {
        let map_color = RGBColor(60, 130, 230).mix(0.45);
        let s = chart.draw_series(cells(m, map_color)).map_err(draw_err(out))?;
        if text {
            s.label("prior map (grey: obstacles it lacks)").legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], map_color.filled()));
        }
    }
    let plan_color = RGBColor(235, 120, 20);
    let n = ep.plans.len();
    let line = |p: &e2enav_msgs::files::PlanLine| p.points.iter().map(|q| (q[0], q[1])).collect::<Vec<_>>();
    for p in ep.plans.iter().take(n.saturating_sub(1)) {
        chart.draw_series(LineSeries::new(line(p), plan_color.mix(0.3).stroke_width(1))).map_err(draw_err(out))?;
    }
    let path: Vec<(f64, f64)> = ep.trace.iter().filter(|t| t.episode == ep.episode).map(|t| (t.x, t.y)).collect();
    let s = chart.draw_series(LineSeries::new(path, COLORS[0].stroke_width(2))).map_err(draw_err(out))?;
    if text {
        s.label("driven path").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], COLORS[0].stroke_width(2)));
    }
    let mut subs: Vec<(f64, f64)> = ep.subgoals.iter().map(|g| (g.policy_goal_odom[0], g.policy_goal_odom[1])).collect();
    subs.dedup();
    let sub_color = COLORS[3];
    let s = chart.draw_series(subs.into_iter().map(|p| Circle::new(p, 2, sub_color.filled()))).map_err(draw_err(out))?;
    if text {
        s.label("subgoals fed to the policy").legend(move |(x, y)| Circle::new((x + 9, y), 3, sub_color.filled()));
    }
    // The trace's first pose is the start (the episode may have run with other task options).
    // The newest plan on top of the rest.
    if let Some(p) = ep.plans.last() {
        let s = chart.draw_series(LineSeries::new(line(p), plan_color.stroke_width(3))).map_err(draw_err(out))?;
        if text {
            s.label(format!("planned route (newest of {n} plans; older faint)")).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], plan_color.stroke_width(3)));
        }
    }
    let start = ep.trace.iter().find(|t| t.episode == ep.episode).map_or((sim.start.x, sim.start.y), |t| (t.x, t.y));
    chart.draw_series(std::iter::once(Circle::new(start, 6, GREEN.filled()))).map_err(draw_err(out))?;
    let g = ep.goal;
    chart.draw_series(std::iter::once(Circle::new((g[0], g[1]), 6, RED.filled()))).map_err(draw_err(out))?;
    chart.draw_series(std::iter::once(PathElement::new(vec![(g[0], g[1]), (g[0] + 0.35 * g[2].cos(), g[1] + 0.35 * g[2].sin())], RED.stroke_width(2)))).map_err(draw_err(out))?;
    if text {
        chart.configure_series_labels().position(SeriesLabelPosition::UpperLeft).background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(draw_err(out))?;
    }
    root.present().map_err(draw_err(out))?;
    Ok(())
}

/// One panel of the command plot: name, y range, and (learned, expert) of a step.
type Series<'a> = (&'a str, f64, f64, Box<dyn Fn(&TraceStep) -> (f64, f64)>);

/// v and ω of a policy along one episode next to the expert's command in the same states.
pub fn commands(label: &str, trace: &[TraceStep], episode: u64, out: &Path) -> Result<(), PlotError> {
    let text = register_font();
    let steps: Vec<&TraceStep> = trace.iter().filter(|t| t.episode == episode).collect();
    let root = BitMapBackend::new(out, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err(out))?;
    let halves = root.split_evenly((2, 1));
    let n = steps.len().max(2) as f64;
    let series: [Series; 2] = [
        ("v (m/s)", -0.05, 0.25, Box::new(|t: &TraceStep| (t.v.unwrap_or(0.0), t.v_expert.unwrap_or(f64::NAN)))),
        ("ω (rad/s)", -2.9, 2.9, Box::new(|t: &TraceStep| (t.w.unwrap_or(0.0), t.w_expert.unwrap_or(f64::NAN)))),
    ];
    for (area, (name, lo, hi, f)) in halves.iter().zip(series) {
        let mut b = ChartBuilder::on(area);
        b.margin(10);
        if text {
            b.caption(format!("{label} vs expert, episode {episode}: {name}"), ("sans-serif", 18)).x_label_area_size(25).y_label_area_size(45);
        }
        let mut chart = b.build_cartesian_2d(0.0..n * 0.2, lo..hi).map_err(draw_err(out))?;
        if text {
            chart.configure_mesh().x_desc("time (s)").draw().map_err(draw_err(out))?;
        }
        let pol: Vec<(f64, f64)> = steps.iter().enumerate().map(|(i, t)| (i as f64 * 0.2, f(t).0)).collect();
        let exp: Vec<(f64, f64)> = steps.iter().enumerate().map(|(i, t)| (i as f64 * 0.2, f(t).1)).collect();
        let a = chart.draw_series(LineSeries::new(pol, COLORS[0].stroke_width(2))).map_err(draw_err(out))?;
        if text {
            a.label(label.to_string()).legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], COLORS[0].stroke_width(2)));
        }
        let e = chart.draw_series(LineSeries::new(exp, COLORS[1].stroke_width(2))).map_err(draw_err(out))?;
        if text {
            e.label("expert (same state)").legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], COLORS[1].stroke_width(2)));
            chart.configure_series_labels().background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(draw_err(out))?;
        }
    }
    root.present().map_err(draw_err(out))?;
    Ok(())
}
