//! Property-based fuzzing of the world parser: mutated shipped worlds and arbitrary text give
//! an error naming the file or a valid world, never a panic; valid worlds instantiate.

use std::path::Path;

use proptest::prelude::*;
use sim_bridge::world::WorldSpec;

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(256)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    #[test]
    fn world_parser_never_panics(world in 0usize..9, which in 0usize..60, junk in ".{0,30}", num in -1e3f64..1e3) {
        let names = ["rooms_a", "rooms_b", "corridor_a", "corridor_b", "clutter_a", "clutter_b", "office", "eval1", "eval2"];
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/worlds");
        let base = std::fs::read_to_string(dir.join(format!("{}.toml", names[world]))).unwrap();
        let mut lines: Vec<String> = base.lines().map(str::to_string).collect();
        let i = which % lines.len();
        // Either junk, or the same key with another number.
        lines[i] = if junk.len() % 2 == 0 { junk.clone() } else { match lines[i].split_once('=') { Some((k, _)) => format!("{k}= {num}"), None => junk.clone() } };
        let text = lines.join("\n");
        match WorldSpec::parse(&text, &dir.join("fuzz.toml")) {
            Ok(spec) => {
                let w = spec.instantiate(1);
                prop_assert!(w.bounds.1.x > w.bounds.0.x);
            }
            Err(e) => prop_assert!(e.to_string().contains("fuzz.toml") || e.to_string().contains("map"), "{}", e),
        }
    }

    #[test]
    fn world_parser_survives_arbitrary_text(text in "\\PC{0,300}") {
        let _ = WorldSpec::parse(&text, Path::new("fuzz.toml"));
    }
}
