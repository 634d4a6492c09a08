//! `omnirange render` on the shipped scenarios and on bad input.

use super::{omnirange, scratch_dir};

#[test]
fn render_writes_omnicam_birdseye_and_top_down_pictures() {
    let out = scratch_dir("render");
    let out_arg = out.to_string_lossy().into_owned();
    let result = omnirange(&[
        "render",
        "scenarios/grassmaze.toml",
        "--frame",
        "3",
        "--frames",
        "2",
        "--training-images",
        "--out",
        &out_arg,
    ]);
    assert!(
        result.status.success(),
        "render failed: {}",
        String::from_utf8_lossy(&result.stderr)
    );
    for frame in ["00003", "00004"] {
        let omni = image::open(out.join(format!("omnip2dx_{frame}_omni.png")))
            .expect("omnicam png")
            .to_rgb8();
        assert_eq!(omni.dimensions(), (1024, 768));
        // Black outside the rim, the robot masked dark in the middle, grass around it.
        assert_eq!(omni.get_pixel(0, 0).0, [0, 0, 0]);
        assert!(omni.get_pixel(512, 384).0.iter().all(|&c| c < 60));
        let grass = omni.get_pixel(512, 384 - 75).0;
        assert!(grass[1] > grass[0] && grass[1] > grass[2], "not green: {grass:?}");
        let bev = image::open(out.join(format!("omnip2dx_{frame}_birdseye.png"))).expect("bev png");
        assert_eq!((bev.width(), bev.height()), (400, 400));
        assert!(out.join(format!("omnip2dx_{frame}_top.png")).exists());
        // --training-images: figure 1 of each frame (the grass maze's robot is a trainer).
        for part in ["a_birdseye_fov", "b_laser_free", "c_training"] {
            let fig = out.join(format!("omnip2dx_{frame}_fig1_{part}.png"));
            assert!(image::open(&fig).is_ok(), "{}", fig.display());
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_bad_scenario_fails_with_file_line_and_field() {
    let dir = scratch_dir("bad");
    let path = dir.join("bad.toml");
    let good = std::fs::read_to_string(super::workspace_root().join("scenarios/factory.toml")).expect("factory");
    std::fs::write(&path, good.replacen("height_m = 3.5", "height_m = -3.5", 1)).expect("write");
    let path_arg = path.to_string_lossy().into_owned();
    let result = omnirange(&["render", &path_arg, "--out", &dir.to_string_lossy()]);
    assert!(!result.status.success());
    let stderr = String::from_utf8_lossy(&result.stderr);
    let line = good.lines().position(|l| l.contains("height_m = 3.5")).expect("line") + 1;
    assert!(
        stderr.contains(&format!(
            "error: {path_arg}:{line}: world.walls[0].height_m: -3.5 must be a finite number > 0"
        )),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unknown_robot_and_frames_past_the_end_are_clear_errors() {
    let dir = scratch_dir("args");
    let d = dir.to_string_lossy().into_owned();
    let result = omnirange(&["render", "scenarios/factory.toml", "--robot", "r9", "--out", &d]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        !result.status.success() && stderr.contains("no robot 'r9'") && stderr.contains("omnip2dx"),
        "{stderr}"
    );
    let result = omnirange(&["render", "scenarios/factory.toml", "--frame", "100000", "--out", &d]);
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        !result.status.success() && stderr.contains("past the end of the run"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
