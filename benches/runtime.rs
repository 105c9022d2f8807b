//! Per-part costs of a tick (criterion): preprocessing, each model, guards, the full tick,
//! and the CNN-LSTM ring-buffer step against re-encoding all 8 frames every tick.
//! Run: `cargo bench --bench runtime`.

use std::path::PathBuf;

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};

use e2enav::ports::realtime::MonotonicClock;
use e2enav::core::control::{Controller, Inputs, ScanGeometry};
use e2enav::core::guards::{GuardInput, GuardPipeline, GuardsConfig};
use e2enav::core::policy::{HeadMode, Policy, StartupStrategy, FEATURES, SEQ_LEN};
use e2enav_msgs::wire::{Goal, LaserScan, Odometry, BEAMS};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn scan(seq: u64) -> LaserScan {
    let mut s = LaserScan { seq, stamp_ns: 1_000, ..LaserScan::default() };
    for (i, r) in s.ranges.iter_mut().enumerate() {
        *r = if i % 9 == 0 { f32::INFINITY } else { 0.4 + ((i as f32) * 0.05).sin().abs() * 3.0 };
    }
    s
}

fn benches(c: &mut Criterion) {
    let s = scan(1);
    let goal = [1.5, -0.5, 0.7];
    let mut cnn = e2enav::ports::model::load_cnn(&repo().join("models/cnn.json")).unwrap();
    let mut lstm = e2enav::ports::model::load_cnn_lstm(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None).unwrap();

    c.bench_function("preprocess (360 beams + goal)", |b| {
        let pre = *cnn.preprocessor();
        let mut l = [0f32; BEAMS];
        let mut g = [0f32; 3];
        b.iter(|| {
            pre.lidar(black_box(&s.ranges), &mut l);
            pre.goal(black_box(goal), &mut g);
            black_box((&l, &g));
        })
    });
    c.bench_function("cnn inference", |b| {
        cnn.prepare(&s.ranges, goal);
        b.iter(|| black_box(cnn.infer().unwrap()))
    });
    c.bench_function("cnn_lstm extractor (one frame)", |b| {
        lstm.prepare(&s.ranges, goal);
        b.iter(|| black_box(*lstm.encode_frame().unwrap()))
    });
    let window = vec![0.1f32; SEQ_LEN * FEATURES];
    c.bench_function("cnn_lstm head (8 x 512)", |b| {
        let mut out = [0f32; 2];
        b.iter(|| {
            lstm.run_head(black_box(&window), &mut out).unwrap();
            black_box(out)
        })
    });
    c.bench_function("cnn_lstm ring step (extractor on new frame + head)", |b| {
        lstm.prepare(&s.ranges, goal);
        b.iter(|| black_box(lstm.infer().unwrap()))
    });
    let mut split = e2enav::ports::model::load_cnn_lstm_with(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None, HeadMode::Split, e2enav::ports::model::Backend::Tract).unwrap();
    c.bench_function("cnn_lstm ring step, split head (extractor + head_project on new frame + head_recurrent)", |b| {
        split.prepare(&s.ranges, goal);
        b.iter(|| black_box(split.infer().unwrap()))
    });
    c.bench_function("cnn_lstm naive step (re-encode 8 frames + head)", |b| {
        let mut buf = vec![0f32; SEQ_LEN * FEATURES];
        let mut out = [0f32; 2];
        b.iter(|| {
            for k in 0..SEQ_LEN {
                lstm.prepare(&s.ranges, goal);
                let f = lstm.encode_frame().unwrap();
                buf[k * FEATURES..(k + 1) * FEATURES].copy_from_slice(f);
            }
            lstm.run_head(&buf, &mut out).unwrap();
            black_box(out)
        })
    });
    c.bench_function("guards", |b| {
        let mut st = GuardPipeline::new(GuardsConfig::default());
        let input = GuardInput { goal_robot: goal, heading_goal: goal, ranges: &s.ranges, angle_min: 0.0, angle_increment: s.angle_increment, range_min: 0.12, range_max: 3.5, odom_pose: None };
        b.iter(|| black_box(st.apply(black_box(0.2), black_box(0.3), &input)))
    });
    let geometry = ScanGeometry { angle_min: 0.0, angle_increment: s.angle_increment };
    for (name, policy) in [
        ("full tick: cnn", Box::new(e2enav::ports::model::load_cnn(&repo().join("models/cnn.json")).unwrap()) as Box<dyn Policy>),
        ("full tick: cnn_lstm", Box::new(e2enav::ports::model::load_cnn_lstm(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None).unwrap())),
        ("full tick: cnn_lstm, split head", Box::new(e2enav::ports::model::load_cnn_lstm_with(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None, HeadMode::Split, e2enav::ports::model::Backend::Tract).unwrap())),
        ("full tick: cnn_lstm, split head, Rust recurrence", Box::new(e2enav::ports::model::load_cnn_lstm_with(&repo().join("models/cnn_lstm.json"), StartupStrategy::RepeatFirst, None, HeadMode::SplitNative, e2enav::ports::model::Backend::Tract).unwrap())),
        // policy.cnn_blend: the start-up CNN runs beside the head every tick once the window is
        // full (the bench's ticks all are: the window fills in the first 8 warm-up iterations).
        ("full tick: cnn_lstm + cnn blend", Box::new(e2enav::ports::model::load_cnn_lstm(&repo().join("models/cnn_lstm.json"), StartupStrategy::CnnFallback, Some(&repo().join("models/cnn.json"))).unwrap().with_cnn_blend(0.5))),
    ] {
        let mut ctl = Controller::new(policy, GuardsConfig::default(), u64::MAX / 4, 50.0, geometry);
        let inputs = Inputs { scan: Some(s), odom: Some(Odometry { stamp_ns: 1_000, ..Default::default() }), goal: Some(Goal { stamp_ns: 0, id: 1, x: 1.5, y: -0.5, theta: 0.7 }) };
        let clock = MonotonicClock;
        c.bench_function(name, |b| b.iter(|| black_box(ctl.tick(1_000, &inputs, &clock))));
    }
}

criterion_group! {
    name = runtime;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(4)).warm_up_time(std::time::Duration::from_secs(1));
    targets = benches
}
criterion_main!(runtime);
