//! Drawing a frame's rows, on up to [`RENDER_THREADS`] threads (issue 14): each thread draws a
//! band of rows through the frame's [`Shader`]; each row's noise offset was drawn in row order
//! beforehand, so the frame is the same for any thread count.

use super::{FrameRenderer, KIND_MASK, KIND_OUTSIDE, MASK_RGB, OUTSIDE_RGB, PixelLabel, RESPONSE_TABLE_LEN, Shader};
use crate::noise::GAUSSIAN_TABLE_LEN;

/// Most threads one frame is drawn with (the machine's parallelism, at most this).
pub const RENDER_THREADS: usize = 4;

pub(super) fn render_threads() -> usize {
    std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(RENDER_THREADS)
}

/// What every row of one frame is drawn from.
pub(super) struct Rows<'a> {
    pub(super) renderer: &'a FrameRenderer,
    pub(super) shader: Shader<'a>,
    pub(super) noise_offsets: &'a [usize],
    pub(super) stride_bytes: usize,
    pub(super) width: usize,
}

impl Rows<'_> {
    /// Draws `rows` into `frame` (starting at the first of them) and `labels` (same).
    pub(super) fn draw(&self, rows: std::ops::Range<usize>, frame: &mut [u8], mut labels: Option<&mut [u8]>) {
        let r = self.renderer;
        let width = self.width;
        let min_stride = width * 3;
        let sub = (r.settings.supersampling.max(1) * r.settings.supersampling.max(1)) as usize;
        // Average of `sub` samples as a multiply: (sum * 2^16/sub + 2^15) >> 16.
        let recip_q16 = (65536 + sub as u32 / 2) / sub as u32;
        let adaptive = r.settings.adaptive && sub == 4;
        let (noise, response) = (&r.noise_levels, r.response.as_ref());
        let first_row = rows.start;
        for v in rows {
            let at = (v - first_row) * self.stride_bytes;
            let row = &mut frame[at..at + min_stride];
            let noise_offset = self.noise_offsets[v];
            let mut ray_index = r.row_ray_start[v] as usize;
            for u in 0..width {
                let out = &mut row[u * 3..u * 3 + 3];
                let (rgb, label) = match r.kinds[v * width + u] {
                    KIND_OUTSIDE => {
                        out.copy_from_slice(&OUTSIDE_RGB);
                        (None, PixelLabel::Outside)
                    }
                    KIND_MASK => (Some(MASK_RGB.map(u32::from)), PixelLabel::SelfMask),
                    _ => {
                        let rays = &r.rays[ray_index..ray_index + sub];
                        let pixel = if adaptive {
                            self.shader.pixel_adaptive(rays)
                        } else {
                            self.shader.pixel(rays, recip_q16)
                        };
                        ray_index += sub;
                        (Some(pixel.0), pixel.1)
                    }
                };
                if let Some(mut rgb) = rgb {
                    if let Some(table) = response {
                        rgb =
                            std::array::from_fn(|c| u32::from(table[c][(rgb[c] as usize).min(RESPONSE_TABLE_LEN - 1)]));
                    }
                    write_with_noise(out, rgb, noise, noise_offset.wrapping_add(u * 3));
                }
                if let Some(l) = labels.as_deref_mut() {
                    l[(v - first_row) * width + u] = label as u8;
                }
            }
        }
    }
}

/// Writes a pixel's colour plus its noise (`noise[offset + c]` per channel, wrapping in the
/// table; no noise table: the colour as is).
#[inline(always)]
fn write_with_noise(out: &mut [u8], rgb: [u32; 3], noise: &[i16], offset: usize) {
    if noise.is_empty() {
        for c in 0..3 {
            out[c] = rgb[c].min(255) as u8;
        }
    } else {
        for c in 0..3 {
            let n = i32::from(noise[offset.wrapping_add(c) & (GAUSSIAN_TABLE_LEN - 1)]);
            out[c] = (rgb[c] as i32 + n).clamp(0, 255) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::{Simulation, parse_scenario};

    #[test]
    fn a_frame_is_the_same_drawn_by_one_thread_or_by_several() {
        let text = include_str!("../../../../scenarios/fleet.toml");
        let mut sim = Simulation::new(parse_scenario(text, "fleet.toml").expect("scenario"));
        let pose = sim.true_pose(0, 5);
        let seed = crate::render::frame_noise_seed(sim.scenario.run.seed, 0, 5);
        let g = sim.robots[0].camera().geometry;
        let stride = g.packed_stride_bytes() + 12; // a padded stride, to split rows at
        let bytes = stride * g.height_px as usize;
        let pixels = g.pixel_count();
        let mut frames = Vec::new();
        for threads in [1, 3, 4] {
            let (mut frame, mut labels) = (vec![0u8; bytes], vec![0u8; pixels]);
            let robot = &mut sim.robots[0];
            robot
                .renderer
                .render_with_threads(&sim.world, pose, seed, &mut frame, stride, Some(&mut labels), threads)
                .expect("render");
            frames.push((frame, labels));
        }
        assert!(
            frames[0] == frames[1] && frames[0] == frames[2],
            "the thread count changed the frame"
        );
    }

    fn factory(adaptive: bool) -> Simulation {
        let text = include_str!("../../../../scenarios/factory.toml");
        let mut scenario = parse_scenario(text, "factory.toml").expect("scenario");
        assert_eq!(scenario.robots[0].camera.supersampling, 2);
        scenario.robots[0].camera.adaptive_supersampling = adaptive;
        Simulation::new(scenario)
    }

    fn draw(sim: &mut Simulation, k: u64, threads: usize) -> (Vec<u8>, Vec<u8>) {
        let pose = sim.true_pose(0, k);
        let seed = crate::render::frame_noise_seed(sim.scenario.run.seed, 0, k);
        let g = sim.robots[0].camera().geometry;
        let (mut frame, mut labels) = (vec![0u8; g.packed_frame_bytes()], vec![0u8; g.pixel_count()]);
        sim.robots[0]
            .renderer
            .render_with_threads(
                &sim.world,
                pose,
                seed,
                &mut frame,
                g.packed_stride_bytes(),
                Some(&mut labels),
                threads,
            )
            .expect("render");
        (frame, labels)
    }

    #[test]
    fn adaptive_supersampling_is_deterministic_and_close_to_all_four_samples() {
        let (mut full, mut adaptive) = (factory(false), factory(true));
        for k in [3, full.frame_count / 2] {
            let a = draw(&mut adaptive, k, 4);
            assert!(
                a == draw(&mut adaptive, k, 1),
                "frame {k}: not the same on 1 and 4 threads"
            );
            let f = draw(&mut full, k, 4);
            let diff: Vec<u64> = a.0.iter().zip(&f.0).map(|(x, y)| u64::from(x.abs_diff(*y))).collect();
            let mean = diff.iter().sum::<u64>() as f64 / diff.len() as f64;
            let labels_agree = a.1.iter().zip(&f.1).filter(|(x, y)| x == y).count() as f64 / a.1.len() as f64;
            // Inside one surface two samples of four differ only by texture detail; at edges
            // all four are shaded, so the frames differ by little on average and labels agree.
            assert!(mean < 1.0, "frame {k}: mean difference {mean:.3} levels");
            assert!(labels_agree > 0.995, "frame {k}: labels agree on {labels_agree:.4}");
            assert!(
                a.0 != f.0,
                "frame {k}: adaptive drew exactly the full frame (was it used?)"
            );
        }
    }
}
