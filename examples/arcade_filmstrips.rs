//! Filmstrips of the four arcade games: 8 frames of a scripted episode each, written to
//! `figures/arcade_<id>_filmstrip.png`. Run with
//! `cargo run --release --example arcade_filmstrips`.

use feint_envs::arcade::{ArcadeConfig, ArcadeEnv, IDS};
use feint_envs::{Action, Env, RgbFrame};
use std::path::Path;

/* Frames to keep: agent steps of the scripted episode. */
const FRAMES: [usize; 8] = [5, 60, 120, 180, 240, 300, 360, 420];

fn main() -> std::io::Result<()> {
    feint::init_process();
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("figures");
    std::fs::create_dir_all(&out)?;
    for &id in IDS {
        /* Play a scripted episode, keeping the chosen frames. */
        let mut env = ArcadeEnv::new(id, ArcadeConfig::default()).expect("arcade id");
        env.reset(1);
        let mut frames: Vec<RgbFrame> = Vec::new();
        let mut total = 0.0;
        for t in 0..=*FRAMES.last().unwrap() {
            if FRAMES.contains(&t) {
                frames.push(env.render());
            }
            let step = env
                .step(&Action::Discrete(env.scripted_action()))
                .expect("valid action");
            total += step.reward;
            if step.done() {
                frames.push(env.render());
                break;
            }
        }

        /* Lay them out and save. */
        let strip = RgbFrame::hstack(&frames, 8, [255, 255, 255]);
        let path = out.join(format!("arcade_{id}_filmstrip.png"));
        strip.save_png(&path)?;
        println!(
            "{} ({} frames, return {total})",
            path.display(),
            frames.len()
        );
    }
    Ok(())
}
