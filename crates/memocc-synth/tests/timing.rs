//! The budget: 60 frames at 640 x 480 well under 30 s on a 2-core machine (release).

mod common;

use memocc_synth::{generate, SynthOptions};

#[test]
fn sixty_frames_at_vga_in_well_under_thirty_seconds() {
    let dir = common::temp_dir("timing");
    let start = std::time::Instant::now();
    let info = generate(&SynthOptions { seed: 1, ..Default::default() }, &dir, &|_, _| {}).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    println!("60 frames at 640x480 in {seconds:.2} s on {} threads", rayon::current_num_threads());
    assert_eq!(info.frames, 60);
    assert!(seconds < 30.0, "{seconds} s");
    let _ = std::fs::remove_dir_all(&dir);
}
