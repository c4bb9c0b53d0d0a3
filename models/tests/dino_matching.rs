//! Which DINO output matches better under a viewpoint change: each real photo against a crop of
//! it (shifted and zoomed by 1.25), the fraction of the crop's patches whose nearest neighbour
//! (cosine) in the full image lies within one patch of the true location, and the median error.
//! This measurement chose `dino::DEFAULT_OUTPUT`; the test keeps that choice honest.
//!
//! The quick test (one photo, 224²) runs with `make test`; the full table (three photos, 224² and
//! 448²) is `cargo test -p rpx-models --test dino_matching -- --ignored --nocapture`.

mod support;

use image::RgbImage;
use rpx_models::dino::{DinoConfig, DinoDescriptor, PatchDescriptors, DEFAULT_OUTPUT};
use rpx_models::registry::Registry;

fn photo(name: &str) -> RgbImage {
    support::opencv_doc_photo(name)
}

struct Score {
    within_one: f32,
    median_err: f32,
}

/// Matches every patch of `crop` (cut from the full image at `offset`) into `full`.
fn score(full: &PatchDescriptors, crop: &PatchDescriptors, offset: (f32, f32)) -> Score {
    let mut errs = Vec::with_capacity(crop.len());
    for j in 0..crop.len() {
        let (x, y) = crop.grid.patch_center_px(j).expect("in range");
        let truth = full.grid.patch_at_px(x + offset.0, y + offset.1).expect("the crop lies inside the photo");
        let (found, _) = full.nearest(crop.row(j)).expect("same dimension");
        let (tc, tr) = full.grid.cell(truth).expect("in range");
        let (fc, fr) = full.grid.cell(found).expect("in range");
        errs.push((tc.abs_diff(fc)).max(tr.abs_diff(fr)) as f32);
    }
    let within_one = errs.iter().filter(|e| **e <= 1.0).count() as f32 / errs.len() as f32;
    errs.sort_by(f32::total_cmp);
    Score { within_one, median_err: errs[errs.len() / 2] }
}

/// A crop of 1/1.25 of each side, shifted by 10% right and 8% down.
fn crop_of(img: &RgbImage) -> (RgbImage, (f32, f32)) {
    let (w, h) = (img.width(), img.height());
    let (cw, ch) = ((w as f32 / 1.25) as u32, (h as f32 / 1.25) as u32);
    let (ox, oy) = (w / 10, h * 8 / 100);
    (image::imageops::crop_imm(img, ox, oy, cw, ch).to_image(), (ox as f32, oy as f32))
}

fn measure(photos: &[&str], size: usize) -> Vec<(String, String, Score)> {
    let registry = Registry::from_env().unwrap_or_else(|e| panic!("needs `make setup`: {e}"));
    let mut rows = Vec::new();
    for output in [DEFAULT_OUTPUT, "patch_tokens", "layer9_tokens"] {
        let dino = DinoDescriptor::from_registry(&registry, DinoConfig::square(size).with_output(output)).unwrap();
        for name in photos {
            let img = photo(name);
            let (crop, offset) = crop_of(&img);
            let full = dino.describe(&img).unwrap();
            let part = dino.describe(&crop).unwrap();
            rows.push((output.to_string(), name.to_string(), score(&full, &part, offset)));
        }
    }
    println!("\n| output | photo | input | NN within 1 patch | median error (patches) |");
    println!("|---|---|---|---|---|");
    for (output, photo, s) in &rows {
        println!("| {output} | {photo} | {size}² | {:.3} | {:.1} |", s.within_one, s.median_err);
    }
    rows
}

fn mean_within(rows: &[(String, String, Score)], output: &str) -> f32 {
    let sel: Vec<f32> = rows.iter().filter(|r| r.0 == output).map(|r| r.2.within_one).collect();
    sel.iter().sum::<f32>() / sel.len() as f32
}

#[test]
fn default_output_matches_a_shifted_zoomed_crop() {
    let rows = measure(&["handSrc.jpg"], 224);
    let default = mean_within(&rows, DEFAULT_OUTPUT);
    let last = mean_within(&rows, "patch_tokens");
    assert!(default >= last, "{DEFAULT_OUTPUT} ({default:.3}) should match at least as well as patch_tokens ({last:.3})");
    assert!(default >= 0.5, "{DEFAULT_OUTPUT}: only {default:.3} of patches matched within one patch");
}

#[test]
#[ignore = "about a minute: the full measurement table behind DEFAULT_OUTPUT"]
fn matching_table() {
    let photos = ["handSrc.jpg", "fruits.jpg", "building.jpg"];
    for size in [224, 448] {
        let rows = measure(&photos, size);
        for output in ["patch_tokens", "layer9_tokens", DEFAULT_OUTPUT] {
            println!("{size}² {output}: mean within one patch {:.3}", mean_within(&rows, output));
        }
        // The claim behind DEFAULT_OUTPUT, at every size and over all three photos.
        let default = mean_within(&rows, DEFAULT_OUTPUT);
        let last = mean_within(&rows, "patch_tokens");
        assert!(default >= last, "{size}²: {DEFAULT_OUTPUT} ({default:.3}) matches worse than patch_tokens ({last:.3})");
    }
}
