//! The pure core: everything between a scan and a command that does not touch the outside
//! world. A control tick is [`control::Controller::tick`]: validate the inputs, move the goal
//! into the robot frame, preprocess ([`preprocess`]), run the policy ([`policy`], the CNN-LSTM
//! with its ring of feature vectors in [`window`], its head's recurrence in Rust in
//! [`lstm_head`]) and pass the command through the guard
//! stages ([`guards`]); [`progress`] stops a robot that no longer gets anywhere, after
//! [`recovery`] has backed it out of each stall; [`route`] turns a goal beyond the
//! lidar's view into local subgoals along a planned path, and [`rotation_shim`] turns the robot
//! in place to a subgoal far off its heading before the policy drives there. [`clock`] defines time as a trait, so tests and the lockstep simulator
//! drive the loop with a manual clock.

pub mod clock;
pub mod control;
pub mod guards;
pub mod lstm_head;
pub mod policy;
pub mod preprocess;
pub mod progress;
pub mod recovery;
pub mod rotation_shim;
pub mod route;
pub mod window;

/// `name()`, `ALL` and `FromStr` for a config enum: the names of the config file, so the CLI
/// parses the same words (without the core depending on a CLI crate).
macro_rules! named_enum {
    ($t:ident { $($v:ident => $n:literal),+ $(,)? }) => {
        impl $t {
            pub const ALL: &'static [$t] = &[$($t::$v),+];
            pub fn name(self) -> &'static str {
                match self { $($t::$v => $n),+ }
            }
        }
        impl std::str::FromStr for $t {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                Self::ALL.iter().copied().find(|k| k.name() == s).ok_or_else(|| {
                    format!("unknown value {s:?}: expected one of {}", Self::ALL.iter().map(|k| k.name()).collect::<Vec<_>>().join(", "))
                })
            }
        }
    };
}
pub(crate) use named_enum;
