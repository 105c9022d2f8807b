//! Stage `ttc`: a time-to-collision check on the commanded arc (the BARN 2024 winner wrapped
//! its learned policy in such a check). The unicycle arc (v, ω) is rolled forward from the
//! robot's pose in steps of at most `step` up to `ttc`; contact is a valid return closer than
//! footprint radius + `margin` to the footprint centre at some step. Returns already that close
//! at t = 0 are ignored (`collision_stop` owns them, and the lidar cannot see inside its own
//! footprint anyway). Predicted contact → no translation (`TtcStop`; turning in place stays
//! allowed, the footprint is round), and translation counts as blocked for `escape`. Runs only
//! when v ≠ 0 after the earlier stages; `ttc = 0` switches it off.
//!
//! Cost: one sin/cos per tick; returns that the arc cannot reach (farther than |v|·ttc +
//! contact distance, or farther than the contact distance from the arc's circle) are rejected
//! before the roll-out, so the roll-out usually checks only a handful of points. No allocation
//! (the candidates live in a fixed array on the stack). No state.

use super::{GuardStage, Scan, Tick};
use e2enav_msgs::wire::{CommandStatus, BEAMS};

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Config {
    /// Time-to-collision bound (s): contact predicted sooner stops translation. 0 = off.
    pub ttc: f64,
    /// Extra clearance (m) added to the footprint radius for contact.
    pub margin: f64,
    /// Roll-out step (s): the arc is checked at least this often.
    pub step: f64,
}

/// The status this stage sets when it acts.
pub const STATUS: CommandStatus = CommandStatus::TtcStop;

/// The most roll-out steps (the validated ranges allow ttc ≤ 10 s at step ≥ 0.01 s).
pub const MAX_STEPS: usize = 1000;

/// `footprint_radius` in m (shared with `collision_stop`).
pub(crate) fn apply(cfg: &Config, footprint_radius: f64, t: &mut Tick, scan: &Scan) {
    if cfg.ttc.is_nan() || cfg.ttc <= 0.0 || t.v == 0.0 {
        return;
    }
    if first_contact(cfg, footprint_radius, t.v, t.w, scan).is_some() {
        t.set(GuardStage::Ttc, 0.0, t.w, STATUS);
        t.blocked = true;
    }
}

/// The time (s) of the first roll-out step at which the arc (v, ω) is in contact with a return,
/// if that happens within `cfg.ttc`. The steps are `cfg.ttc / n` apart for the smallest `n`
/// that makes them at most `cfg.step` (the last step is at exactly `cfg.ttc`; contact found
/// there began between the last two steps, so before `cfg.ttc`).
pub(crate) fn first_contact(cfg: &Config, footprint_radius: f64, v: f64, w: f64, scan: &Scan) -> Option<f64> {
    let contact = footprint_radius + cfg.margin;
    let contact2 = contact * contact;
    let far = v.abs() * cfg.ttc + contact;
    let far2 = far * far;
    // The arc lies on a circle of curvature κ = ω / v about (0, 1/κ) (a line for κ = 0).
    // Mirrored so that it curves left (k ≥ 0, y flipped with it).
    let kappa = w / v;
    let (k, flip) = if kappa < 0.0 { (-kappa, -1.0) } else { (kappa, 1.0) };
    let mut cands = [(0.0f64, 0.0f64); BEAMS];
    let mut n_cands = 0;
    for (r, c, s) in scan.returns() {
        let d2 = r * r;
        if d2 < contact2 || d2 > far2 {
            continue; // already in contact (not ours), or out of reach within the bound
        }
        let (x, y) = (r * c, r * s);
        // Signed distance of the point from the arc's circle, |p − centre| − radius, in a form
        // that stays exact as κ → 0 (where it becomes −y, the distance from the line).
        let yf = y * flip;
        let dev = (k * d2 - 2.0 * yf) / ((k * x).hypot(k * yf - 1.0) + 1.0);
        if dev.abs() >= contact + 1e-9 {
            continue; // the footprint centre never comes close enough (NaN is kept)
        }
        cands[n_cands] = (x, y);
        n_cands += 1;
    }
    if n_cands == 0 {
        return None;
    }
    let cands = &cands[..n_cands];
    let n = ((cfg.ttc / cfg.step - 1e-9).ceil().max(1.0) as usize).min(MAX_STEPS);
    let h = cfg.ttc / n as f64;
    // One step of the arc in the frame of its start: (v h · sin φ / φ, v h · (1 − cos φ) / φ).
    let phi = w * h;
    let (sin_phi, cos_phi) = phi.sin_cos();
    let (sinc, cosc) = if phi.abs() < 1e-4 { (1.0 - phi * phi / 6.0, phi / 2.0 - phi * phi * phi / 24.0) } else { (sin_phi / phi, (1.0 - cos_phi) / phi) };
    let (dx, dy) = (v * h * sinc, v * h * cosc);
    let (mut px, mut py, mut hc, mut hs) = (0.0, 0.0, 1.0, 0.0);
    for step in 1..=n {
        px += hc * dx - hs * dy;
        py += hs * dx + hc * dy;
        (hc, hs) = (hc * cos_phi - hs * sin_phi, hs * cos_phi + hc * sin_phi);
        if cands.iter().any(|&(x, y)| (x - px) * (x - px) + (y - py) * (y - py) < contact2) {
            return Some(step as f64 * h);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::super::test_util::*;
    use super::super::{BeamDirs, GuardPipeline, GuardsConfig};
    use super::*;

    const RADIUS: f64 = 0.105;

    fn cfg() -> Config {
        GuardsConfig::default().ttc
    }

    /// Run the stage alone on (v, ω) and `ranges`.
    fn stage(cfg: &Config, v: f64, w: f64, ranges: &[f32; BEAMS]) -> Tick {
        let inp = input([2.0, 0.0, 0.0], ranges);
        let mut d = BeamDirs::default();
        let scan = Scan { input: &inp, dirs: d.update(inp.angle_min, inp.angle_increment), extra: &[] };
        let mut t = Tick::new(v, w);
        apply(cfg, RADIUS, &mut t, &scan);
        t
    }

    fn contact_time(cfg: &Config, v: f64, w: f64, ranges: &[f32; BEAMS]) -> Option<f64> {
        let inp = input([2.0, 0.0, 0.0], ranges);
        let mut d = BeamDirs::default();
        let scan = Scan { input: &inp, dirs: d.update(inp.angle_min, inp.angle_increment), extra: &[] };
        first_contact(cfg, RADIUS, v, w, &scan)
    }

    #[test]
    fn curving_into_a_return_beside_the_path_stops() {
        let r = beside_left();
        // The left arc touches it after 0.7 s: stop translating, keep the turn.
        let t = stage(&cfg(), 0.22, 1.0, &r);
        assert_eq!((t.v, t.w, t.status, t.changed_by, t.blocked), (0.0, 1.0, STATUS, GuardStage::Ttc.bit(), true));
        let tc = contact_time(&cfg(), 0.22, 1.0, &r).unwrap();
        assert!((tc - 0.7).abs() < 1e-9, "{tc}");
        // Driving straight past it (0.156 m off, footprint 0.105 m), or curving away: no stop.
        for w in [0.0, -1.0, 1e-12] {
            let t = stage(&cfg(), 0.22, w, &r);
            assert_eq!((t.v, t.status, t.blocked), (0.22, CommandStatus::Policy, false), "ω = {w}");
        }
        // A wider margin makes the straight pass a contact too.
        let wide = Config { margin: 0.06, ..cfg() };
        assert_eq!(stage(&wide, 0.22, 0.0, &r).status, STATUS);
    }

    #[test]
    fn contact_time_of_a_return_straight_ahead() {
        let mut r = free();
        r[0] = 0.5;
        // Contact at (0.5 − 0.105) / 0.22 = 1.8 s: beyond the 1 s bound.
        assert_eq!(stage(&cfg(), 0.22, 0.0, &r).status, CommandStatus::Policy);
        assert_eq!(contact_time(&cfg(), 0.22, 0.0, &r), None);
        let long = Config { ttc: 3.0, ..cfg() };
        let tc = contact_time(&long, 0.22, 0.0, &r).unwrap();
        assert!(tc >= (0.5 - RADIUS) / 0.22 && tc - (0.5 - RADIUS) / 0.22 <= long.step, "{tc}");
        // At 0.3 m: contact after (0.3 − 0.105) / 0.22 = 0.89 s: stop.
        r[0] = 0.3;
        let t = stage(&cfg(), 0.22, 0.0, &r);
        assert_eq!((t.v, t.status, t.blocked), (0.0, STATUS, true));
        let tc = contact_time(&cfg(), 0.22, 0.0, &r).unwrap();
        assert!((tc - 0.9).abs() < 1e-9, "{tc}");
        // Slower, the same return is more than 1 s away.
        assert_eq!(stage(&cfg(), 0.1, 0.0, &r).status, CommandStatus::Policy);
        // The step size bounds the resolution: a bound that is not a multiple of it still
        // ends exactly at the bound.
        let odd = Config { ttc: 0.87, step: 0.2, ..cfg() };
        assert_eq!(contact_time(&odd, 0.22, 0.0, &r), None, "contact at 0.886 s > 0.87 s");
        let odd = Config { ttc: 0.9, step: 0.2, ..cfg() };
        assert!((contact_time(&odd, 0.22, 0.0, &r).unwrap() - 0.9).abs() < 1e-9);
    }

    #[test]
    fn zero_ttc_disables_the_check() {
        let mut r = free();
        r[0] = 0.3;
        let off = Config { ttc: 0.0, ..cfg() };
        let t = stage(&off, 0.22, 0.0, &r);
        assert_eq!((t.v, t.status, t.changed_by, t.blocked), (0.22, CommandStatus::Policy, 0, false));
        let mut g = GuardPipeline::new(GuardsConfig { ttc: off, ..GuardsConfig::default() });
        g.set_previous(0.22, 0.0);
        assert_eq!(g.apply(0.22, 0.0, &input([2.0, 0.0, 0.0], &r)).status, CommandStatus::Policy);
        // With the default bound, the pipeline stops (and escape turns: the policy does not).
        let mut g = GuardPipeline::new(GuardsConfig::default());
        g.set_previous(0.22, 0.0);
        let out = g.apply(0.22, 0.0, &input([2.0, 0.0, 0.0], &r));
        assert_eq!((out.v, out.status, out.changed_by), (0.0, CommandStatus::Escape, GuardStage::Ttc.bit() | GuardStage::Escape.bit()));
    }

    #[test]
    fn returns_already_in_contact_at_the_start_are_ignored() {
        let margin = Config { margin: 0.05, ..cfg() }; // contact distance 0.155 m
        // 0.15 m at 60°: inside the contact distance now; driving on passes 0.13 m from it.
        let mut r = free();
        r[60] = 0.15;
        assert_eq!(stage(&margin, 0.22, 0.0, &r).status, CommandStatus::Policy);
        // 0.16 m at 60°: outside now, and the straight path comes within 0.139 m: contact.
        r[60] = 0.16;
        assert_eq!(stage(&margin, 0.22, 0.0, &r).status, STATUS);
        // Invalid returns never count.
        let mut r = free();
        r[0] = f32::NAN;
        r[1] = 0.11; // under range_min
        r[2] = 4.0; // over range_max
        assert_eq!(stage(&cfg(), 0.22, 0.0, &r).status, CommandStatus::Policy);
    }

    #[test]
    fn reversing_rolls_the_arc_backwards_and_turning_in_place_passes() {
        let mut r = free();
        r[180] = 0.2; // behind: contact after (0.2 − 0.105) / 0.15 = 0.63 s when reversing
        assert_eq!(stage(&cfg(), -0.15, 0.0, &r).status, STATUS);
        assert_eq!(stage(&cfg(), 0.15, 0.0, &r).status, CommandStatus::Policy);
        let mut r = free();
        r[0] = 0.2;
        assert_eq!(stage(&cfg(), -0.15, 0.0, &r).status, CommandStatus::Policy);
        // v = 0: nothing to stop, whatever is near.
        let t = stage(&cfg(), 0.0, 2.0, &r);
        assert_eq!((t.v, t.w, t.status, t.blocked), (0.0, 2.0, CommandStatus::Policy, false));
    }

    /// The rejections before the roll-out never drop a contact: compare with a plain roll-out
    /// of every return at the closed-form arc positions.
    #[test]
    fn early_rejection_keeps_every_contact() {
        let mut seed = 0x9e3779b97f4a7c15u64;
        let mut next = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut contacts = 0;
        for case in 0..3000 {
            let mut r = free();
            for _ in 0..3 {
                r[(next() * BEAMS as f64) as usize] = (0.12 + next() * 1.5) as f32;
            }
            let v = (next() - 0.3) * 0.5;
            let w = match case % 4 {
                0 => 0.0,
                1 => (next() - 0.5) * 1e-5,
                _ => (next() - 0.5) * 6.0,
            };
            let c = Config { ttc: 0.2 + next() * 2.0, margin: next() * 0.1, step: 0.01 + next() * 0.2 };
            let got = contact_time(&c, v, w, &r);
            // Reference: every valid return, positions from the closed form.
            let n = ((c.ttc / c.step - 1e-9).ceil() as usize).max(1);
            let h = c.ttc / n as f64;
            let reach = RADIUS + c.margin;
            let mut want = None;
            'steps: for k in 1..=n {
                let t = k as f64 * h;
                let (px, py) = if w == 0.0 { (v * t, 0.0) } else { (v / w * (w * t).sin(), v / w * (1.0 - (w * t).cos())) };
                for (i, &ri) in r.iter().enumerate() {
                    if !ri.is_finite() || v == 0.0 {
                        continue;
                    }
                    let a = i as f64 * (std::f32::consts::TAU / 360.0) as f64;
                    let (x, y) = (ri as f64 * a.cos(), ri as f64 * a.sin());
                    if x.hypot(y) < reach {
                        continue;
                    }
                    if (x - px).hypot(y - py) < reach {
                        want = Some(t);
                        break 'steps;
                    }
                }
            }
            contacts += want.is_some() as u32;
            match (got, want) {
                (Some(a), Some(b)) => assert!((a - b).abs() < 1e-9, "case {case}: {a} vs {b}"),
                (a, b) => assert_eq!(a, b, "case {case}: v {v}, ω {w}, {c:?}"),
            }
        }
        assert!(contacts > 100, "the cases include contacts: {contacts}");
    }
}
