//! The route layer's costs, side by side in one process (medians and tails, this machine):
//! planning time on the largest shipped map (warehouse, map_server PGM, as the route layer's
//! prior map under its rolling window) for 5–20 m goals, and
//! the CNN-LSTM tick with the route layer off and on (planner on its thread), interleaved, and
//! the layer's own share of a tick (the scan into the rolling grid, the subgoal).
//! Run: `cargo bench --bench route` (about 1 min).

use std::path::PathBuf;
use std::time::Instant;

use e2enav::core::clock::ManualClock;
use e2enav::core::control::{Controller, Inputs, ScanGeometry};
use e2enav::core::guards::GuardsConfig;
use e2enav::core::policy::StartupStrategy;
use e2enav::core::route::obstacles::ObstacleGrid;
use e2enav::core::route::subgoal::ScanView;
use e2enav::core::route::{plan, PlanOutcome, PlanRequest, PriorMap, RouteConfig, RouteLayer};
use e2enav::ports::planner::ThreadPlanner;
use e2enav_msgs::wire::{Goal, LaserScan, Odometry, BEAMS};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn scan_at(k: u64, t: u64) -> LaserScan {
    let mut s = LaserScan { seq: k, stamp_ns: t, ..LaserScan::default() };
    for (i, r) in s.ranges.iter_mut().enumerate() {
        *r = if i % 7 == 0 { f32::INFINITY } else { 0.6 + ((i as f32) * 0.05 + k as f32 * 0.01).sin().abs() * 2.8 };
    }
    s
}

fn main() {
    let cfg = RouteConfig { enabled: true, ..RouteConfig::default() };
    // 1. Planning time on the warehouse map as the route layer's prior map (map_server PGM),
    //    free start/goal pairs 5–20 m apart, the rolling window around the start still empty.
    let map = e2enav_planning::map_server::OccupancyGrid::load(&repo().join("config/worlds/maps/warehouse.yaml")).expect("warehouse.yaml");
    let prior = PriorMap::new(&map, &cfg);
    let size = [prior.width as f64 * prior.resolution, prior.height as f64 * prior.resolution];
    let free = |x: f64, y: f64| (-4..=4).all(|dr| (-4..=4).all(|dc| !prior.is_occupied(x + dc as f64 * 0.05, y + dr as f64 * 0.05)));
    let mut req = PlanRequest::for_config(&cfg);
    let half = req.cells as f64 * req.resolution / 2.0;
    let mut seed = 7u64;
    let mut rnd = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut times, mut found) = (Vec::new(), 0);
    while times.len() < 30 {
        let (sx, sy, gx, gy) = (rnd() * size[0], rnd() * size[1], rnd() * size[0], rnd() * size[1]);
        let d = (gx - sx).hypot(gy - sy);
        if !(5.0..=20.0).contains(&d) || !free(sx, sy) || !free(gx, gy) {
            continue;
        }
        // The window's corner on the map's cell lattice, the window centred on the start.
        let snap = |v: f64, o: f64| o + ((v - half - o) / req.resolution).round() * req.resolution;
        req.origin = [snap(sx, prior.origin[0]), snap(sy, prior.origin[1])];
        req.start = [sx, sy];
        req.goal = [gx, gy];
        let t0 = Instant::now();
        let p = plan(&req, &cfg, Some(&prior));
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        found += usize::from(matches!(p, PlanOutcome::Path(_)));
    }
    println!("route plan on the warehouse map as the prior map ({} × {} cells at {} m) with the {} × {} rolling window, 30 free pairs 5–20 m apart, {found} with a path:", prior.width, prior.height, prior.resolution, req.cells, req.cells);
    let (p50, p99, max) = (pct(&mut times, 0.5), pct(&mut times, 0.99), pct(&mut times, 1.0));
    println!("| plan | p50 | p99 | max |\n|---|---|---|---|\n| A* + distance transform, prior map + window | {p50:.1} ms | {p99:.1} ms | {max:.1} ms |\n");
    let mut window = PlanRequest::for_config(&cfg);
    window.origin = [-12.0, -12.0];
    window.start = [0.0, 0.0];
    window.goal = [10.0, 3.0];
    let mut wt: Vec<f64> = (0..20)
        .map(|_| {
            let t0 = Instant::now();
            std::hint::black_box(plan(&window, &cfg, None));
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    println!("| default rolling window ({} cells, empty, 10.4 m goal) | {:.1} ms | {:.1} ms | {:.1} ms |\n", window.cells * window.cells, pct(&mut wt, 0.5), pct(&mut wt, 0.99), pct(&mut wt, 1.0));

    // 2. The CNN-LSTM tick, route off and on, interleaved (the robot drives 2 cm per tick).
    let geometry = ScanGeometry { angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32 };
    let load = || e2enav::ports::model::load_cnn_lstm(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None).expect("models/cnn_lstm.json");
    let mut off = Controller::new(Box::new(load()), GuardsConfig::default(), u64::MAX / 4, 50.0, geometry);
    let mut on = Controller::new(Box::new(load()), GuardsConfig::default(), u64::MAX / 4, 50.0, geometry).with_route(RouteLayer::new(cfg, None), Box::new(ThreadPlanner::start(cfg, None).expect("planner thread")));
    let clock = ManualClock::new(0);
    let (mut t_off, mut t_on) = (Vec::new(), Vec::new());
    for k in 1..=600u64 {
        let t = k * 200_000_000;
        let inputs = Inputs {
            scan: Some(scan_at(k, t)),
            odom: Some(Odometry { stamp_ns: t, seq: k, x: 0.02 * k as f64, ..Default::default() }),
            goal: Some(Goal { stamp_ns: 0, id: 1, x: 15.0, y: 2.0, theta: 0.0 }),
        };
        for (c, out) in [(&mut off, &mut t_off), (&mut on, &mut t_on)] {
            let t0 = Instant::now();
            std::hint::black_box(c.tick(t, &inputs, &clock));
            if k > 50 {
                out.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
    }
    let plans = on.route().map_or(0, |r| r.plans);
    println!("CNN-LSTM tick, 550 ticks each after 50 warm-up, interleaved; the route layer received {plans} plans:");
    println!("| route layer | p50 | p99 | max |\n|---|---|---|---|");
    for (name, v) in [("off", &mut t_off), ("on", &mut t_on)] {
        println!("| {name} | {:.3} ms | {:.3} ms | {:.3} ms |", pct(v, 0.5), pct(v, 0.99), pct(v, 1.0));
    }
    // Join section 2's planner thread before section 3 starts its own, so one planner runs at a time.
    drop((off, on));

    // 3. The layer's own work per tick, without the policy: the scan into the rolling grid
    //    (rays cleared, returns marked), as shipped and as the plain ray walk it must equal
    //    (interleaved, same scans), and the whole update (grid, plan hand-off, subgoal).
    let mut grid = ObstacleGrid::new(&cfg);
    let mut plain = ObstacleGrid::new(&cfg);
    let mut layer = RouteLayer::new(cfg, None);
    let mut planner = ThreadPlanner::start(cfg, None).expect("planner thread");
    let (mut t_obs, mut t_plain, mut t_upd) = (Vec::new(), Vec::new(), Vec::new());
    for k in 1..=2000u64 {
        let t = k * 200_000_000;
        let s = scan_at(k, t);
        let view = ScanView { ranges: &s.ranges, angle_min: 0.0, angle_increment: std::f32::consts::TAU / BEAMS as f32, range_min: 0.12, range_max: 3.5 };
        let pose = (0.02 * k as f64, 0.0, 0.001 * k as f64);
        grid.recentre(pose.0, pose.1);
        plain.recentre(pose.0, pose.1);
        let t0 = Instant::now();
        grid.observe(pose, &view);
        t_obs.push(t0.elapsed().as_secs_f64() * 1e6);
        let t0 = Instant::now();
        plain.observe_plain(pose, &view);
        t_plain.push(t0.elapsed().as_secs_f64() * 1e6);
        let t0 = Instant::now();
        std::hint::black_box(layer.update(t, pose, (15.0, 2.0, 0.0), 1, &view, &mut planner));
        t_upd.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    assert_eq!(grid.count_occupied(), plain.count_occupied(), "observe and the plain ray walk disagree");
    let ratio = pct(&mut t_obs.clone(), 0.5) / pct(&mut t_plain.clone(), 0.5);
    println!("\nthe route layer's own work per tick, 2000 ticks interleaved (the bench scan: 360 beams, 0.6–3.4 m, every 7th no return):");
    println!("| work | p50 | p99 | max |\n|---|---|---|---|");
    for (name, v) in [("scan into the rolling grid (`ObstacleGrid::observe`, shipped)", &mut t_obs), ("the same, plain ray walk (`observe_plain`: `floor` per point, the reference)", &mut t_plain), ("whole update (grid, plan hand-off, subgoal; `RouteLayer::update`)", &mut t_upd)] {
        println!("| {name} | {:.0} µs | {:.0} µs | {:.0} µs |", pct(v, 0.5), pct(v, 0.99), pct(v, 1.0));
    }
    println!("observe ÷ plain, medians: {ratio:.2}");
}
