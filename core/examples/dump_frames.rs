//! Writes frames FIRST..=LAST of a recording as color/*.png and depth/*.png into a folder.
//! `cargo build --workspace --examples && target/debug/examples/dump_frames REC.mcap OUT_DIR FIRST LAST`
//! (to look at what a stage saw; the whole recording is read, the other frames skipped).
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 5 {
        return Err("usage: dump_frames REC.mcap OUT_DIR FIRST LAST".into());
    }
    let (first, last): (u64, u64) = (a[3].parse()?, a[4].parse()?);
    let rec = rpx_core::recording::Recording::open(std::path::Path::new(&a[1]))?;
    let frames = rec.frames()?.filter(|f| f.as_ref().map_or(true, |f| (first..=last).contains(&f.index)));
    let n = rpx_core::recording::export_frames(frames, std::path::Path::new(&a[2]))?;
    println!("{n} frames");
    Ok(())
}
