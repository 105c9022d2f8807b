//! The guards: a pipeline of named stages (nav2-style) that the policy's command passes before
//! it goes out. Each stage is its own module with its own config, state and status:
//!
//! | stage | status when it acts | what it does |
//! |---|---|---|
//! | [`non_finite`] | `NonFinite` | non-finite v or ω → (0, 0); the goal checker then skips this tick |
//! | [`goal_checker`] | `AligningToGoal`, `GoalReached` | latched xy / yaw goal tolerance: turn to the goal heading, then stop |
//! | [`velocity_limiter`] | `Limited` (only over `Policy`) | velocity clamp and acceleration limit (braking exempt) |
//! | [`collision_stop`] | `CollisionStop` | a return in the swept corridor ahead → no translation |
//! | [`ttc`] | `TtcStop` | the commanded arc reaches a return within the time-to-collision bound → no translation |
//! | [`escape`] | `Escape` | translation blocked and the policy barely turns (the ω asked for, before the acceleration limit) → turn in place to the freer side (or towards the goal's side) |
//!
//! [`GuardsConfig::order`] says which stages run and in which order (validated: `non_finite`
//! first, `velocity_limiter` present, `escape` after the stages that block translation).
//! With `enabled = false` only `non_finite` and `velocity_limiter` run ("guards off").
//! After the last stage a final invariant always holds: the command is finite, inside the
//! limits, and within the acceleration limits of the last command (braking exempt) — also
//! when a stage after the limiter (escape) set it. [`Guarded::changed_by`] has the
//! [`GuardStage::bit`] of each stage that changed (v, ω); the status names the last stage that acted, with the precedence the statuses had
//! when the guards were one function (the limiter's `Limited` never hides another status).
//!
//! The stages that look for obstacles (`collision_stop`, `ttc`, and a recovery's reverse) also
//! see the returns [`blind_zone`] remembers inside the lidar's blind zone (nearer than
//! `range_min`, where the scan shows nothing).
//!
//! Stale or invalid input is handled before the policy runs (see `control`). Pure: no clock,
//! no IPC, no allocation per call (fixed arrays; the beam direction table is cached).

use e2enav_msgs::wire::{CommandStatus, BEAMS};
pub use e2enav_msgs::wire::GuardStage;

pub mod blind_zone;
pub mod collision_stop;
pub mod escape;
pub mod goal_checker;
pub mod non_finite;
pub mod ttc;
pub mod velocity_limiter;

/// A change of v or ω smaller than this is no change (for `changed_by` and the limiter).
pub(crate) const EPS: f64 = 1e-9;

/// The base's limits, shared with the simulator (one definition, in the contract crate).
pub use e2enav_msgs::robot::Limits;

/// Validated guard configuration (from the `[guards]` tables via [`RawGuards::validate`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GuardsConfig {
    /// Master switch: false = only non_finite and velocity_limiter run ("guards off" in evaluations).
    pub enabled: bool,
    /// The stages that run, in this order.
    #[serde(serialize_with = "serialize_order")]
    pub order: heapless::Vec<GuardStage, 6>,
    /// Footprint radius (m), shared by collision_stop and ttc.
    pub footprint_radius: f64,
    pub goal_checker: goal_checker::Config,
    pub velocity_limiter: velocity_limiter::Config,
    pub collision_stop: collision_stop::Config,
    pub ttc: ttc::Config,
    pub escape: escape::Config,
    /// Remember returns within this radius (m) of the robot, for when they fall inside the
    /// lidar's blind zone ([`blind_zone`]); 0 = off.
    pub blind_zone_memory: f64,
}

/// `order` as its stage names (`GuardStage` has no serde impl of its own).
fn serialize_order<S: serde::Serializer>(order: &heapless::Vec<GuardStage, 6>, s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(order.iter().map(|stage| stage.name()))
}

impl Default for GuardsConfig {
    /// The shipped defaults (`config/runtime.toml`), burger limits at 5 Hz.
    fn default() -> Self {
        Self {
            enabled: true,
            order: GuardStage::ALL.into_iter().collect(),
            footprint_radius: e2enav_msgs::robot::BURGER_RADIUS,
            goal_checker: goal_checker::Config { xy_tolerance: 0.20, yaw_tolerance: 0.15, align_gain: 1.5, align_w_max: 1.2 },
            velocity_limiter: velocity_limiter::Config { limits: Limits::BURGER_FORWARD, dt: 0.2 },
            collision_stop: collision_stop::Config { stop_distance: 0.20, side_margin: 0.0, corridor: collision_stop::Corridor::Straight },
            ttc: ttc::Config { ttc: 1.0, margin: 0.0, step: 0.05 },
            escape: escape::Config { w: 0.6, side: escape::Side::Freer, contact_m: 0.0, clear_v: 0.05 },
            blind_zone_memory: 0.3,
        }
    }
}

impl GuardsConfig {
    /// Whether `stage` runs at all with this config (in `order`, and not switched off by
    /// `enabled = false`). A stage that runs may still leave a command alone.
    pub fn runs(&self, stage: GuardStage) -> bool {
        self.order.contains(&stage) && (self.enabled || matches!(stage, GuardStage::NonFinite | GuardStage::VelocityLimiter))
    }
}

/// What the guards see besides the command.
#[derive(Debug, Clone, Copy)]
pub struct GuardInput<'a> {
    /// Goal in the robot frame (x, y, θ).
    pub goal_robot: [f64; 3],
    /// The goal the policy steers to this tick, robot frame: the route layer's subgoal, else
    /// `goal_robot`. Where an escape turn heads (`guards.escape.side`).
    pub heading_goal: [f64; 3],
    pub ranges: &'a [f32; BEAMS],
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    /// The robot's odom-frame pose (x, y, θ) at this scan, for the blind-zone memory; `None`:
    /// nothing is remembered.
    pub odom_pose: Option<[f64; 3]>,
}

impl GuardInput<'_> {
    /// A valid return: finite and within [range_min, range_max] (below range_min is the
    /// sensor's blind zone, not an obstacle).
    pub(crate) fn valid(&self, r: f32) -> bool {
        r.is_finite() && r >= self.range_min && r <= self.range_max
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guarded {
    pub v: f64,
    pub w: f64,
    pub status: CommandStatus,
    /// bit [`GuardStage::bit`] per stage that changed (v, ω)
    pub changed_by: u32,
}

/// One command on its way through the stages.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Tick {
    pub v: f64,
    pub w: f64,
    pub status: CommandStatus,
    pub changed_by: u32,
    /// A stage (collision_stop, ttc) stopped translation this tick: escape may turn.
    pub blocked: bool,
    /// The turn asked for: the last ω set by the policy or a stage other than the velocity
    /// limiter. Escape judges "the policy barely turns" by this, not by the limited ω: while an
    /// escape turn is the previous command, the acceleration limit holds a policy turning the
    /// other way near zero for a tick, and judged by that the escape would latch itself.
    pub asked_w: f64,
}

impl Tick {
    pub(crate) fn new(v: f64, w: f64) -> Self {
        Self { v, w, status: CommandStatus::Policy, changed_by: 0, blocked: false, asked_w: w }
    }

    /// `stage` sets the command to (v, ω) with `status`; its bit is set if that changed v or ω.
    pub(crate) fn set(&mut self, stage: GuardStage, v: f64, w: f64, status: CommandStatus) {
        if differs(self.v, v) || differs(self.w, w) {
            self.changed_by |= stage.bit();
        }
        // Only a changed ω is an ask: collision_stop and ttc pass the limited ω on unchanged.
        if stage != GuardStage::VelocityLimiter && differs(self.w, w) {
            self.asked_w = w;
        }
        self.v = v;
        self.w = w;
        self.status = status;
    }
}

/// More than [`EPS`] apart, or not comparable (a non-finite value replaced counts as a change).
pub(crate) fn differs(a: f64, b: f64) -> bool {
    let d = (a - b).abs();
    d.is_nan() || d > EPS
}

/// (cos, sin) of each beam angle, for one (angle_min, angle_increment): the stages that look
/// at the scan need no trigonometry per tick.
#[derive(Debug, Clone)]
pub(crate) struct BeamDirs {
    dirs: [(f64, f64); BEAMS],
    /// Bit patterns of the (angle_min, angle_increment) the table is for.
    key: Option<(u32, u32)>,
}

impl Default for BeamDirs {
    fn default() -> Self {
        Self { dirs: [(1.0, 0.0); BEAMS], key: None }
    }
}

impl BeamDirs {
    /// The table for this scan geometry (recomputed only when the geometry changes).
    pub(crate) fn update(&mut self, angle_min: f32, angle_increment: f32) -> &[(f64, f64); BEAMS] {
        let key = Some((angle_min.to_bits(), angle_increment.to_bits()));
        if self.key != key {
            for (i, d) in self.dirs.iter_mut().enumerate() {
                let a = angle_min as f64 + i as f64 * angle_increment as f64;
                *d = (a.cos(), a.sin());
            }
            self.key = key;
        }
        &self.dirs
    }
}

/// The scan as the stages see it: the input and its beam direction table.
#[derive(Clone, Copy)]
pub(crate) struct Scan<'a> {
    pub input: &'a GuardInput<'a>,
    pub dirs: &'a [(f64, f64); BEAMS],
    /// Returns remembered inside the blind zone ([`blind_zone`]), robot frame (r, cos, sin).
    pub extra: &'a [(f64, f64, f64)],
}

impl Scan<'_> {
    /// (r, cos, sin) of every valid return of the scan, then the remembered ones.
    pub(crate) fn returns(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        self.scan_returns().chain(self.extra.iter().copied())
    }

    /// The scan's own valid returns only.
    fn scan_returns(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        self.input.ranges.iter().zip(self.dirs).filter(|(&r, _)| self.input.valid(r)).map(|(&r, &(c, s))| (r as f64, c, s))
    }

    /// The scan with the blind-zone memory updated from it and its extra returns attached.
    fn remembered<'b>(input: &'b GuardInput<'b>, dirs: &'b mut BeamDirs, memory: &'b mut blind_zone::BlindZoneMemory, radius: f64) -> Scan<'b> {
        let dirs = dirs.update(input.angle_min, input.angle_increment);
        memory.update(radius, input, Scan { input, dirs, extra: &[] }.scan_returns());
        Scan { input, dirs, extra: memory.extra() }
    }
}

/// The guard stages with their state, run in the configured order.
#[derive(Debug, Clone)]
pub struct GuardPipeline {
    cfg: GuardsConfig,
    dirs: BeamDirs,
    goal_checker: goal_checker::GoalChecker,
    velocity_limiter: velocity_limiter::VelocityLimiter,
    escape: escape::Escape,
    blind_zone: blind_zone::BlindZoneMemory,
}

impl GuardPipeline {
    pub fn new(cfg: GuardsConfig) -> Self {
        Self { cfg, dirs: BeamDirs::default(), goal_checker: Default::default(), velocity_limiter: Default::default(), escape: Default::default(), blind_zone: Default::default() }
    }

    pub fn config(&self) -> &GuardsConfig {
        &self.cfg
    }

    /// New goal: forget the goal checker's latches and the escape's turn side.
    pub fn reset(&mut self) {
        self.goal_checker.reset();
        self.escape.reset();
    }

    /// The last command that went out (the acceleration limit's reference). A non-finite
    /// value counts as 0.
    pub fn set_previous(&mut self, v: f64, w: f64) {
        let finite_or_zero = |x: f64| if x.is_finite() { x } else { 0.0 };
        self.velocity_limiter.prev = (finite_or_zero(v), finite_or_zero(w));
    }

    pub fn goal_reached(&self) -> bool {
        self.goal_checker.goal_reached()
    }

    /// The goal's position was reached (latched): the robot only turns to the goal heading now.
    pub fn xy_reached(&self) -> bool {
        self.goal_checker.xy_reached()
    }

    /// Pass the policy's (v, ω) through the stages.
    pub fn apply(&mut self, v: f64, w: f64, input: &GuardInput) -> Guarded {
        let Self { cfg, dirs, goal_checker, velocity_limiter, escape, blind_zone } = self;
        let scan = Scan::remembered(input, dirs, blind_zone, cfg.blind_zone_memory);
        let limits = cfg.velocity_limiter.limits;
        let mut t = Tick::new(v, w);
        for &stage in &cfg.order {
            match stage {
                GuardStage::NonFinite => non_finite::apply(&mut t),
                GuardStage::VelocityLimiter => velocity_limiter.apply(&cfg.velocity_limiter, &mut t),
                _ if !cfg.enabled => {}
                GuardStage::GoalChecker => goal_checker.apply(&cfg.goal_checker, &mut t, input.goal_robot),
                GuardStage::CollisionStop => collision_stop::apply(&cfg.collision_stop, cfg.footprint_radius, &mut t, &scan),
                GuardStage::Ttc => ttc::apply(&cfg.ttc, cfg.footprint_radius, &mut t, &scan),
                GuardStage::Escape => escape.apply(&cfg.escape, limits.w_max, &mut t, &scan, &|| collision_stop::obstacle_ahead(&cfg.collision_stop, cfg.footprint_radius, &scan, true)),
            }
        }
        // Final invariant, whatever the stages did: finite, inside the limits, and no larger a
        // change from the last command than the acceleration limits allow (braking excepted),
        // so a stage after the velocity limiter (escape's turn, clear-out) is limited too.
        if !(t.v.is_finite() && t.w.is_finite()) {
            t.set(GuardStage::NonFinite, 0.0, 0.0, CommandStatus::NonFinite);
        }
        let (v, w) = velocity_limiter.limited(&cfg.velocity_limiter, limits.v_min.min(0.0), t.v, t.w);
        if differs(t.v, v) || differs(t.w, w) {
            t.set(GuardStage::VelocityLimiter, v, w, t.status);
        }
        velocity_limiter.prev = (t.v, t.w);
        Guarded { v: t.v, w: t.w, status: t.status, changed_by: t.changed_by }
    }
}

impl GuardPipeline {
    /// A recovery's straight reverse at `v` (< 0, no turning): the base's acceleration limit
    /// applies, the policy's `v_min` does not (a recovery may reverse, down to −`v_max`).
    /// `None` when the corridor the footprint sweeps backwards (collision_stop's, mirrored)
    /// holds a return, whatever `enabled` and `order` say: nothing else looks behind the robot.
    pub fn reverse(&mut self, v: f64, input: &GuardInput) -> Option<Guarded> {
        let scan = Scan::remembered(input, &mut self.dirs, &mut self.blind_zone, self.cfg.blind_zone_memory);
        if !(v.is_finite() && v < 0.0) || collision_stop::obstacle_ahead(&self.cfg.collision_stop, self.cfg.footprint_radius, &scan, false) {
            return None;
        }
        let (l, dt) = (self.cfg.velocity_limiter.limits, self.cfg.velocity_limiter.dt);
        let (pv, pw) = self.velocity_limiter.prev;
        // `min(0)`: a base still rolling forward faster than one acceleration step can undo is
        // braked to a stop first (braking is never limited), never kept moving forward.
        let v = velocity_limiter::accel_limit(v.max(-l.v_max), pv, l.acc_v * dt).min(0.0);
        let w = velocity_limiter::accel_limit(0.0, pw, l.acc_w * dt);
        self.velocity_limiter.prev = (v, w);
        Some(Guarded { v, w, status: CommandStatus::BackingUp, changed_by: 0 })
    }
}

/// Raw TOML of the `[guards]` table and its sub-tables (unknown keys refused). The velocity
/// limiter has no table: it takes the `[limits]` table and the control period.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGuards {
    pub enabled: bool,
    pub order: Vec<String>,
    pub footprint_radius_m: f64,
    pub goal_checker: RawGoalChecker,
    pub collision_stop: RawCollisionStop,
    pub ttc: RawTtc,
    pub escape: RawEscape,
    pub blind_zone_memory_m: f64,
}

/// `[guards.goal_checker]`
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGoalChecker {
    pub xy_tolerance_m: f64,
    pub yaw_tolerance_rad: f64,
    pub align_gain: f64,
    pub align_w_max: f64,
}

/// `[guards.collision_stop]`
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCollisionStop {
    pub stop_distance_m: f64,
    pub side_margin_m: f64,
    pub corridor: collision_stop::Corridor,
}

/// `[guards.ttc]`
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTtc {
    pub ttc_s: f64,
    pub margin_m: f64,
    pub step_s: f64,
}

/// `[guards.escape]`
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawEscape {
    pub w: f64,
    pub side: escape::Side,
    pub contact_m: f64,
    pub clear_v: f64,
}

#[derive(Debug, thiserror::Error)]
#[error("key `{key}` = {value}: expected {expected}")]
pub struct GuardConfigError {
    pub key: String,
    pub value: String,
    pub expected: String,
}

impl GuardConfigError {
    fn new(key: &str, value: impl Into<String>, expected: impl Into<String>) -> Self {
        Self { key: key.into(), value: value.into(), expected: expected.into() }
    }
}

/// `v` if finite and in [lo, hi], else an error naming `key`.
fn in_range(key: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<f64, GuardConfigError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(v)
    } else {
        Err(GuardConfigError::new(key, v.to_string(), format!("a value in [{lo}, {hi}] {unit}")))
    }
}

impl RawGuards {
    /// Check ranges and the stage order. `limits` is the validated `[limits]` table, `dt` the
    /// control period (s). Keys in errors are full paths, e.g. `guards.ttc.ttc_s`, `guards.order`.
    pub fn validate(&self, limits: Limits, dt: f64) -> Result<GuardsConfig, GuardConfigError> {
        let order = self.validate_order()?;
        let g = &self.goal_checker;
        let c = &self.collision_stop;
        let t = &self.ttc;
        Ok(GuardsConfig {
            enabled: self.enabled,
            order,
            footprint_radius: in_range("guards.footprint_radius_m", self.footprint_radius_m, 0.0, 1.0, "m")?,
            goal_checker: goal_checker::Config {
                xy_tolerance: in_range("guards.goal_checker.xy_tolerance_m", g.xy_tolerance_m, 0.01, 1.0, "m")?,
                yaw_tolerance: in_range("guards.goal_checker.yaw_tolerance_rad", g.yaw_tolerance_rad, 0.01, 1.0, "rad")?,
                align_gain: in_range("guards.goal_checker.align_gain", g.align_gain, 0.1, 10.0, "1/s")?,
                align_w_max: in_range("guards.goal_checker.align_w_max", g.align_w_max, 0.05, limits.w_max, "rad/s (≤ limits.w_max)")?,
            },
            velocity_limiter: velocity_limiter::Config { limits, dt },
            collision_stop: collision_stop::Config {
                stop_distance: in_range("guards.collision_stop.stop_distance_m", c.stop_distance_m, 0.0, 1.0, "m")?,
                side_margin: in_range("guards.collision_stop.side_margin_m", c.side_margin_m, 0.0, 0.5, "m")?,
                corridor: c.corridor,
            },
            ttc: ttc::Config {
                ttc: in_range("guards.ttc.ttc_s", t.ttc_s, 0.0, 10.0, "s (0 = off)")?,
                margin: in_range("guards.ttc.margin_m", t.margin_m, 0.0, 0.5, "m")?,
                step: in_range("guards.ttc.step_s", t.step_s, 0.01, 0.5, "s")?,
            },
            escape: escape::Config {
                w: in_range("guards.escape.w", self.escape.w, 0.0, limits.w_max, "rad/s (≤ limits.w_max, 0 = off)")?,
                side: self.escape.side,
                contact_m: in_range("guards.escape.contact_m", self.escape.contact_m, 0.0, 0.5, "m (0 = off)")?,
                clear_v: in_range("guards.escape.clear_v", self.escape.clear_v, 0.01, limits.v_max.max(0.01), "m/s (≤ limits.v_max)")?,
            },
            blind_zone_memory: in_range("guards.blind_zone_memory_m", self.blind_zone_memory_m, 0.0, 1.0, "m (0 = off)")?,
        })
    }

    fn validate_order(&self) -> Result<heapless::Vec<GuardStage, 6>, GuardConfigError> {
        const KEY: &str = "guards.order";
        let list = || format!("{:?}", self.order);
        let mut order = heapless::Vec::<GuardStage, 6>::new();
        for name in &self.order {
            let Some(stage) = GuardStage::from_name(name) else {
                let known: Vec<&str> = GuardStage::ALL.iter().map(|s| s.name()).collect();
                return Err(GuardConfigError::new(KEY, format!("{name:?}"), format!("stage names, each one of {}", known.join(", "))));
            };
            if order.contains(&stage) {
                return Err(GuardConfigError::new(KEY, list(), format!("each stage at most once (`{name}` is there twice)")));
            }
            // Cannot overflow: at most one of each of the six stages.
            order.push(stage).map_err(|_| GuardConfigError::new(KEY, list(), "at most 6 stages"))?;
        }
        if order.first() != Some(&GuardStage::NonFinite) {
            return Err(GuardConfigError::new(KEY, list(), "`non_finite` first (no stage may see a non-finite command)"));
        }
        if !order.contains(&GuardStage::VelocityLimiter) {
            return Err(GuardConfigError::new(KEY, list(), "a list with `velocity_limiter` (the limits always apply)"));
        }
        let pos = |s: GuardStage| order.iter().position(|&o| o == s);
        if let Some(e) = pos(GuardStage::Escape) {
            for blocker in [GuardStage::CollisionStop, GuardStage::Ttc] {
                if pos(blocker).is_some_and(|b| b > e) {
                    return Err(GuardConfigError::new(KEY, list(), format!("`escape` after `{}` (it turns when that stage blocked translation)", blocker.name())));
                }
            }
        }
        Ok(order)
    }
}

#[cfg(test)]
pub(crate) mod test_util {
    use super::*;

    pub fn free() -> [f32; BEAMS] {
        [f32::INFINITY; BEAMS]
    }

    /// One beam per degree, beam 0 straight ahead, counter-clockwise (left) positive.
    pub fn input(goal: [f64; 3], ranges: &[f32; BEAMS]) -> GuardInput<'_> {
        GuardInput { goal_robot: goal, heading_goal: goal, ranges, angle_min: 0.0, angle_increment: std::f32::consts::TAU / 360.0, range_min: 0.12, range_max: 3.5, odom_pose: None }
    }

    /// The beam direction table for `input`'s geometry.
    pub fn dirs(input: &GuardInput) -> BeamDirs {
        let mut d = BeamDirs::default();
        d.update(input.angle_min, input.angle_increment);
        d
    }

    /// The shipped config with the wider collision corridor these tests' geometry was written
    /// for (0.25 m ahead, footprint + 0.04 m to the side: the default until the BARN-like tune
    /// worlds narrowed it; the shipped corridor has its own test in `collision_stop`).
    pub fn wide() -> GuardsConfig {
        GuardsConfig { collision_stop: collision_stop::Config { stop_distance: 0.25, side_margin: 0.04, corridor: collision_stop::Corridor::Straight }, ..GuardsConfig::default() }
    }

    pub fn pipeline() -> GuardPipeline {
        GuardPipeline::new(wide())
    }

    /// The test config ([`wide`]) with `stage` removed from the order.
    pub fn without(stage: GuardStage) -> GuardsConfig {
        let mut cfg = wide();
        cfg.order.retain(|&s| s != stage);
        cfg
    }

    /// A beam-45 return at 0.22 m: 0.156 m ahead and 0.156 m to the left. Outside the
    /// collision corridor, and driving straight on passes it 0.156 m off (footprint 0.105 m),
    /// but the left arc (0.22 m/s, 1 rad/s) touches it after 0.7 s.
    pub fn beside_left() -> [f32; BEAMS] {
        let mut r = free();
        r[45] = 0.22;
        r
    }
}

#[cfg(test)]
mod tests {
    use super::test_util::*;
    use super::*;

    const GOAL_FAR: [f64; 3] = [2.0, 0.0, 0.0];

    #[test]
    fn a_recovery_reverses_only_with_a_clear_corridor_behind_and_within_the_acceleration_limit() {
        let mut g = GuardPipeline::new(GuardsConfig::default());
        let r = free();
        // From rest: the acceleration step (2.5 m/s² · 0.2 s) allows −0.1 at once; ω braked to 0.
        g.set_previous(0.0, 0.8);
        let out = g.reverse(-0.1, &input(GOAL_FAR, &r)).expect("nothing behind");
        assert_eq!((out.v, out.w, out.status, out.changed_by), (-0.1, 0.0, CommandStatus::BackingUp, 0));
        // Never faster backwards than the base's v_max, although the policy's v_min is 0.
        assert_eq!(g.reverse(-1.0, &input(GOAL_FAR, &r)).unwrap().v, -0.22);
        // A return 0.15 m straight behind (in the mirrored corridor): refused …
        let mut behind = free();
        behind[180] = 0.15;
        assert!(g.reverse(-0.1, &input(GOAL_FAR, &behind)).is_none());
        // … also with the guards off: nothing else looks behind the robot.
        let mut off = GuardPipeline::new(GuardsConfig { enabled: false, ..GuardsConfig::default() });
        assert!(off.reverse(-0.1, &input(GOAL_FAR, &behind)).is_none());
        // The same return ahead does not stop a reverse; a non-finite or forward v is refused.
        let mut ahead = free();
        ahead[0] = 0.15;
        assert!(g.reverse(-0.1, &input(GOAL_FAR, &ahead)).is_some());
        assert!(g.reverse(f64::NAN, &input(GOAL_FAR, &r)).is_none());
        assert!(g.reverse(0.1, &input(GOAL_FAR, &r)).is_none());
        // A slow acceleration limit and the robot still at 0.22 m/s forward: a stop, not forward.
        let mut cfg = GuardsConfig::default();
        cfg.velocity_limiter.limits.acc_v = 0.01;
        let mut slow = GuardPipeline::new(cfg);
        slow.set_previous(0.22, 0.0);
        assert_eq!(slow.reverse(-0.1, &input(GOAL_FAR, &r)).unwrap().v, 0.0);
    }

    #[test]
    fn changed_by_names_the_changing_stages() {
        let r = free();
        let mut g = pipeline();
        // The policy's own command: nothing changed.
        let out = g.apply(0.1, 0.2, &input(GOAL_FAR, &r));
        assert_eq!((out.status, out.changed_by), (CommandStatus::Policy, 0));
        // Non-finite: only non_finite changed it (the limiter brakes to 0 without a change).
        let out = g.apply(f64::NAN, 0.0, &input(GOAL_FAR, &r));
        assert_eq!((out.status, out.changed_by), (CommandStatus::NonFinite, GuardStage::NonFinite.bit()));
        // Too fast: the limiter.
        let out = g.apply(1.0, 0.0, &input(GOAL_FAR, &r));
        assert_eq!((out.v, out.status, out.changed_by), (0.22, CommandStatus::Limited, GuardStage::VelocityLimiter.bit()));
        // Too fast towards an obstacle, not turning: limiter, collision stop, escape.
        let mut blocked = free();
        blocked[0] = 0.2;
        let out = g.apply(1.0, 0.0, &input(GOAL_FAR, &blocked));
        assert_eq!(out.status, CommandStatus::Escape);
        assert_eq!(out.changed_by, GuardStage::VelocityLimiter.bit() | GuardStage::CollisionStop.bit() | GuardStage::Escape.bit());
        assert_eq!(GuardStage::in_mask(out.changed_by).collect::<Vec<_>>(), [GuardStage::VelocityLimiter, GuardStage::CollisionStop, GuardStage::Escape]);
        // Curving into a return within the TTC bound: ttc alone.
        let mut g = pipeline();
        g.set_previous(0.22, 1.0);
        let out = g.apply(0.22, 1.0, &input(GOAL_FAR, &beside_left()));
        assert_eq!((out.v, out.w, out.status, out.changed_by), (0.0, 1.0, CommandStatus::TtcStop, GuardStage::Ttc.bit()));
        // At the goal with the policy already stopped: the goal checker's status, but no change.
        let mut g = pipeline();
        let out = g.apply(0.0, 0.0, &input([0.05, 0.0, 0.05], &r));
        assert_eq!((out.status, out.changed_by), (CommandStatus::GoalReached, 0));
        let out = g.apply(0.1, 0.0, &input([0.05, 0.0, 0.05], &r));
        assert_eq!((out.status, out.changed_by), (CommandStatus::GoalReached, GuardStage::GoalChecker.bit()));
    }

    #[test]
    fn order_is_honoured() {
        let r = beside_left();
        // Default order: ttc stops the arc into the return.
        let mut g = pipeline();
        g.set_previous(0.22, 1.0);
        assert_eq!(g.apply(0.22, 1.0, &input(GOAL_FAR, &r)).status, CommandStatus::TtcStop);
        // Without ttc in the order the same arc passes.
        let mut g = GuardPipeline::new(without(GuardStage::Ttc));
        g.set_previous(0.22, 1.0);
        let out = g.apply(0.22, 1.0, &input(GOAL_FAR, &r));
        assert_eq!((out.v, out.w, out.status, out.changed_by), (0.22, 1.0, CommandStatus::Policy, 0));
        // Without escape a blocked, non-turning command stays a plain collision stop.
        let mut blocked = free();
        blocked[0] = 0.2;
        let out = pipeline().apply(0.2, 0.0, &input(GOAL_FAR, &blocked));
        assert_eq!(out.status, CommandStatus::Escape);
        let out = GuardPipeline::new(without(GuardStage::Escape)).apply(0.2, 0.0, &input(GOAL_FAR, &blocked));
        assert_eq!((out.v, out.w, out.status), (0.0, 0.0, CommandStatus::CollisionStop));
        // Limiter before the goal checker: the goal checker sees the limited command, and its
        // in-place turn is acceleration-limited all the same by the final invariant.
        let cfg = GuardsConfig { order: [GuardStage::NonFinite, GuardStage::VelocityLimiter, GuardStage::GoalChecker].into_iter().collect(), ..GuardsConfig::default() };
        let out = GuardPipeline::new(cfg).apply(0.0, 0.0, &input([0.05, 0.0, 1.0], &free()));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::AligningToGoal));
        assert!((out.w - 0.64).abs() < 1e-12, "the final invariant limits the turn: {out:?}");
        let out = pipeline().apply(0.0, 0.0, &input([0.05, 0.0, 1.0], &free()));
        assert_eq!((out.v, out.status), (0.0, CommandStatus::AligningToGoal));
        assert!((out.w - 0.64).abs() < 1e-12, "default order: the turn is acceleration-limited: {out:?}");
    }

    #[test]
    fn guards_off_runs_only_non_finite_and_the_limiter() {
        let cfg = GuardsConfig { enabled: false, ..GuardsConfig::default() };
        assert!(cfg.runs(GuardStage::NonFinite) && cfg.runs(GuardStage::VelocityLimiter));
        assert!(!cfg.runs(GuardStage::GoalChecker) && !cfg.runs(GuardStage::CollisionStop) && !cfg.runs(GuardStage::Ttc) && !cfg.runs(GuardStage::Escape));
        assert!(!without(GuardStage::Ttc).runs(GuardStage::Ttc) && without(GuardStage::Ttc).runs(GuardStage::Escape));
        let mut g = GuardPipeline::new(cfg);
        let mut blocked = free();
        blocked[0] = 0.15;
        g.set_previous(0.22, 1.0);
        assert_eq!(g.apply(0.22, 1.0, &input([0.05, 0.0, 0.0], &blocked)).status, CommandStatus::Policy);
        assert_eq!(g.apply(0.22, 1.0, &input(GOAL_FAR, &beside_left())).status, CommandStatus::Policy);
        assert!(!g.goal_reached());
        assert_eq!(g.apply(f64::NAN, 1.0, &input(GOAL_FAR, &blocked)).status, CommandStatus::NonFinite);
        let out = g.apply(1.0, 0.0, &input(GOAL_FAR, &blocked));
        assert_eq!((out.v, out.status), (0.22, CommandStatus::Limited));
    }

    #[test]
    fn output_is_finite_and_inside_the_limits_whatever_the_previous_command() {
        let r = free();
        for (pv, pw) in [(-1.0, 0.0), (5.0, -9.0), (f64::NAN, f64::INFINITY), (0.0, 0.0)] {
            for (v, w) in [(0.1, 0.1), (-0.3, 3.0), (f64::NAN, 0.0), (1e9, -1e9)] {
                let mut g = pipeline();
                g.set_previous(pv, pw);
                let out = g.apply(v, w, &input(GOAL_FAR, &r));
                assert!(out.v.is_finite() && out.w.is_finite(), "{out:?}");
                assert!((0.0..=0.22).contains(&out.v) && out.w.abs() <= 2.84, "prev ({pv}, {pw}), cmd ({v}, {w}): {out:?}");
            }
        }
    }

    #[test]
    fn reset_forgets_the_goal_latches() {
        let r = free();
        let mut g = pipeline();
        g.apply(0.1, 0.0, &input([0.05, 0.0, 0.05], &r));
        assert!(g.goal_reached());
        g.reset();
        assert!(!g.goal_reached());
        assert_eq!(g.apply(0.1, 0.0, &input(GOAL_FAR, &r)).status, CommandStatus::Policy);
    }

    const SNIPPET: &str = r#"
[guards]
enabled = true
order = ["non_finite", "goal_checker", "velocity_limiter", "collision_stop", "ttc", "escape"]
footprint_radius_m = 0.105
blind_zone_memory_m = 0.3
[guards.goal_checker]
xy_tolerance_m = 0.20
yaw_tolerance_rad = 0.15
align_gain = 1.5
align_w_max = 1.2
[guards.collision_stop]
stop_distance_m = 0.20
side_margin_m = 0.0
corridor = "straight"
[guards.ttc]
ttc_s = 1.0
margin_m = 0.0
step_s = 0.05
[guards.escape]
w = 0.6
side = "freer"
contact_m = 0.0
clear_v = 0.05
"#;

    /// The `[guards]` tables of a file (the rest of the file ignored).
    #[derive(Debug, serde::Deserialize)]
    struct File {
        guards: RawGuards,
    }

    fn parse(text: &str) -> Result<GuardsConfig, String> {
        let f: File = toml::from_str(text).map_err(|e| e.to_string())?;
        f.guards.validate(Limits::BURGER_FORWARD, 1.0 / 5.0).map_err(|e| e.to_string())
    }

    #[test]
    fn the_documented_tables_parse_to_the_defaults() {
        assert_eq!(parse(SNIPPET).unwrap(), GuardsConfig::default());
        // The same, as a bare `RawGuards` (the tables without the `guards.` prefix).
        let bare = SNIPPET.replace("[guards]", "").replace("[guards.", "[");
        let raw: RawGuards = toml::from_str(&bare).unwrap();
        assert_eq!(raw.validate(Limits::BURGER_FORWARD, 0.2).unwrap(), GuardsConfig::default());
    }

    #[test]
    fn the_shipped_runtime_toml_has_the_default_guards() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/runtime.toml");
        assert_eq!(parse(&std::fs::read_to_string(path).unwrap()).unwrap(), GuardsConfig::default());
    }

    #[test]
    fn config_serializes_the_order_by_name() {
        let json = serde_json::to_value(GuardsConfig::default()).unwrap();
        assert_eq!(json["order"], serde_json::json!(["non_finite", "goal_checker", "velocity_limiter", "collision_stop", "ttc", "escape"]));
        assert_eq!(json["ttc"]["ttc"], 1.0);
    }

    #[test]
    fn validation_errors_name_the_full_key_value_and_expectation() {
        let order = r#"order = ["non_finite", "goal_checker", "velocity_limiter", "collision_stop", "ttc", "escape"]"#;
        let with_order = |o: &str| parse(&SNIPPET.replace(order, &format!("order = {o}"))).unwrap_err();
        // Unknown stage name: the known ones listed.
        let e = with_order(r#"["non_finite", "velocity_limiter", "bogus"]"#);
        assert!(e.contains("`guards.order`") && e.contains("\"bogus\""), "{e}");
        for name in ["non_finite", "goal_checker", "velocity_limiter", "collision_stop", "ttc", "escape"] {
            assert!(e.contains(name), "{e}");
        }
        // Duplicate.
        let e = with_order(r#"["non_finite", "velocity_limiter", "ttc", "ttc"]"#);
        assert!(e.contains("`guards.order`") && e.contains("at most once") && e.contains("`ttc`"), "{e}");
        // non_finite not first, or missing.
        let e = with_order(r#"["velocity_limiter", "non_finite"]"#);
        assert!(e.contains("`guards.order`") && e.contains("[\"velocity_limiter\", \"non_finite\"]") && e.contains("`non_finite` first"), "{e}");
        let e = with_order("[]");
        assert!(e.contains("`guards.order`") && e.contains("`non_finite` first"), "{e}");
        // No velocity limiter.
        let e = with_order(r#"["non_finite", "collision_stop"]"#);
        assert!(e.contains("`guards.order`") && e.contains("velocity_limiter"), "{e}");
        // Escape before a stage that blocks translation.
        let e = with_order(r#"["non_finite", "velocity_limiter", "collision_stop", "escape", "ttc"]"#);
        assert!(e.contains("`guards.order`") && e.contains("`escape` after `ttc`"), "{e}");
        let e = with_order(r#"["non_finite", "escape", "velocity_limiter", "collision_stop"]"#);
        assert!(e.contains("`escape` after `collision_stop`"), "{e}");
        // Valid reduced orders.
        assert!(parse(&SNIPPET.replace(order, r#"order = ["non_finite", "velocity_limiter"]"#)).is_ok());
        assert!(parse(&SNIPPET.replace(order, r#"order = ["non_finite", "velocity_limiter", "escape", "goal_checker"]"#)).is_ok());
        // Ranges: the full key, the value and the range with its unit.
        let e = parse(&SNIPPET.replace("ttc_s = 1.0", "ttc_s = 12.0")).unwrap_err();
        assert!(e.contains("`guards.ttc.ttc_s`") && e.contains("= 12") && e.contains("[0, 10] s"), "{e}");
        let e = parse(&SNIPPET.replace("ttc_s = 1.0", "ttc_s = -0.5")).unwrap_err();
        assert!(e.contains("`guards.ttc.ttc_s`") && e.contains("-0.5"), "{e}");
        let e = parse(&SNIPPET.replace("step_s = 0.05", "step_s = 0.001")).unwrap_err();
        assert!(e.contains("`guards.ttc.step_s`") && e.contains("[0.01, 0.5] s"), "{e}");
        let e = parse(&SNIPPET.replace("\nmargin_m = 0.0", "\nmargin_m = nan")).unwrap_err();
        assert!(e.contains("`guards.ttc.margin_m`") && e.contains("NaN"), "{e}");
        let e = parse(&SNIPPET.replace("xy_tolerance_m = 0.20", "xy_tolerance_m = 2.0")).unwrap_err();
        assert!(e.contains("`guards.goal_checker.xy_tolerance_m`") && e.contains("[0.01, 1] m"), "{e}");
        let e = parse(&SNIPPET.replace("align_w_max = 1.2", "align_w_max = 3.0")).unwrap_err();
        assert!(e.contains("`guards.goal_checker.align_w_max`") && e.contains("2.84") && e.contains("limits.w_max"), "{e}");
        let e = parse(&SNIPPET.replace("w = 0.6", "w = 3.0")).unwrap_err();
        assert!(e.contains("`guards.escape.w`") && e.contains("2.84"), "{e}");
        let e = parse(&SNIPPET.replace("clear_v = 0.05", "clear_v = 0.5")).unwrap_err();
        assert!(e.contains("`guards.escape.clear_v`") && e.contains("0.5") && e.contains("limits.v_max"), "{e}");
        let e = parse(&SNIPPET.replace("footprint_radius_m = 0.105", "footprint_radius_m = 1.5")).unwrap_err();
        assert!(e.contains("`guards.footprint_radius_m`") && e.contains("[0, 1] m"), "{e}");
        let e = parse(&SNIPPET.replace("side_margin_m = 0.0", "side_margin_m = 0.6")).unwrap_err();
        assert!(e.contains("`guards.collision_stop.side_margin_m`") && e.contains("[0, 0.5] m"), "{e}");
        let e = parse(&SNIPPET.replace("stop_distance_m = 0.20", "stop_distance_m = -0.1")).unwrap_err();
        assert!(e.contains("`guards.collision_stop.stop_distance_m`"), "{e}");
        // ttc_s = 0 is valid (the check off).
        assert_eq!(parse(&SNIPPET.replace("ttc_s = 1.0", "ttc_s = 0.0")).unwrap().ttc.ttc, 0.0);
        // Unknown and missing keys are refused by the parser.
        let e = parse(&SNIPPET.replace("step_s = 0.05", "step_s = 0.05\nhorizon_s = 2.0")).unwrap_err();
        assert!(e.contains("horizon_s"), "{e}");
        let e = parse(&SNIPPET.replace("\nmargin_m = 0.0\n", "\n")).unwrap_err();
        assert!(e.contains("margin_m"), "{e}");
        let e = parse(&SNIPPET.replace("corridor = \"straight\"", "corridor = \"curved\"")).unwrap_err();
        assert!(e.contains("corridor") && e.contains("straight") && e.contains("arc"), "{e}");
        assert_eq!(parse(&SNIPPET.replace("corridor = \"straight\"", "corridor = \"arc\"")).unwrap().collision_stop.corridor, collision_stop::Corridor::Arc);
        let e = parse(&SNIPPET.replace("side = \"freer\"", "side = \"sideways\"")).unwrap_err();
        assert!(e.contains("side") && e.contains("freer") && e.contains("toward_goal"), "{e}");
        let e = parse(&SNIPPET.replace("[guards.escape]\nw = 0.6\nside = \"freer\"\ncontact_m = 0.0\nclear_v = 0.05\n", "")).unwrap_err();
        assert!(e.contains("escape"), "{e}");
        // The error's fields, for callers that wrap it with the file name.
        let f: File = toml::from_str(&SNIPPET.replace("ttc_s = 1.0", "ttc_s = 12.0")).unwrap();
        let e = f.guards.validate(Limits::BURGER_FORWARD, 0.2).unwrap_err();
        assert_eq!((e.key.as_str(), e.value.as_str(), e.expected.as_str()), ("guards.ttc.ttc_s", "12", "a value in [0, 10] s (0 = off)"));
    }
}
