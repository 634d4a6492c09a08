//! Renderer, laser and ray-table benchmarks on the paper worlds.
#![allow(clippy::expect_used)] // a benchmark of shipped scenarios: failing loudly is right

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use world::{FrameRenderer, RenderSettings, Simulation, parse_scenario};

const FACTORY: &str = include_str!("../../../scenarios/factory.toml");
const GRASSMAZE: &str = include_str!("../../../scenarios/grassmaze.toml");

fn simulation(text: &str, name: &str, supersampling: u32, adaptive: bool) -> Simulation {
    let mut scenario = parse_scenario(text, name).expect("shipped scenario");
    scenario.robots[0].camera.supersampling = supersampling;
    scenario.robots[0].camera.adaptive_supersampling = adaptive;
    Simulation::new(scenario)
}

fn render_frames(c: &mut Criterion) {
    let mut group = c.benchmark_group("render_1024x768");
    group.sample_size(30);
    for (name, text) in [("factory", FACTORY), ("grassmaze", GRASSMAZE)] {
        for (ss, adaptive) in [(1u32, false), (2, false), (2, true)] {
            let mut sim = simulation(text, name, ss, adaptive);
            let g = sim.robots[0].camera().geometry;
            let mut frame = vec![0u8; g.packed_frame_bytes()];
            let stride = g.packed_stride_bytes();
            // A frame well into the route (not the start pose).
            let k = std::env::var("BENCH_FRAME")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or((sim.frame_count / 3).max(1));
            let variant = if adaptive { "_adaptive" } else { "" };
            group.bench_function(format!("{name}/supersampling_{ss}{variant}"), |b| {
                b.iter(|| {
                    sim.render_frame(0, black_box(k), &mut frame, stride, None)
                        .expect("render")
                })
            });
        }
    }
    group.finish();
}

fn laser_and_tables(c: &mut Criterion) {
    let mut sim = simulation(FACTORY, "factory", 1, false);
    let k = sim.frame_count / 3;
    c.bench_function("laser_scan_181_beams/factory", |b| {
        b.iter(|| sim.laser_scan(0, black_box(k)))
    });
    let camera = *sim.robots[0].camera();
    for ss in [1u32, 2] {
        let settings = RenderSettings {
            supersampling: ss,
            adaptive: false,
            azimuth_bins: 2048,
            pixel_noise_sigma: 2.0,
            colour_response: omnicam::ColourResponse::NEUTRAL,
        };
        c.bench_function(&format!("ray_table_1024x768/supersampling_{ss}"), |b| {
            b.iter(|| FrameRenderer::new(black_box(camera), settings, 1))
        });
    }
}

criterion_group!(benches, render_frames, laser_and_tables);
criterion_main!(benches);
