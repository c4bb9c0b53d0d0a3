//! The robot's head camera over ROS 1 (feature `intera`): one colour image, one depth image
//! (`sensor_msgs/Image`) paired by nearest header stamp, and the `sensor_msgs/CameraInfo`.
//!
//! [`receive`] subscribes to the three topics and collects messages until it holds a
//! CameraInfo and a colour/depth pair whose stamps are at most `max_skew` apart (the latest such
//! pair), or until `timeout`: then the error names the topics that stayed silent, or the
//! smallest colour–depth stamp gap seen. Encodings and sizes are the caller's to check
//! (`rpx_executor::observation::Observation::from_ros` does).
//!
//! ```no_run
//! use std::time::Duration;
//! use rpx_robot::intera::camera::{receive, CameraTopics};
//! let m = receive("http://localhost:11311", "rpx_camera", &CameraTopics::default(), Duration::from_millis(50), Duration::from_secs(5))?;
//! println!("{} {}×{}", m.color.encoding, m.color.width, m.color.height);
//! # Ok::<(), rpx_robot::intera::camera::CameraError>(())
//! ```

use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::ros::{CameraInfo, Image};

/// The topics of the head camera (defaults: a RealSense-style driver's names).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraTopics {
    /// `sensor_msgs/Image`, rgb8 or bgr8.
    pub color: String,
    /// `sensor_msgs/Image` registered to the colour image, 16UC1 (mm) or 32FC1 (m).
    pub depth: String,
    /// `sensor_msgs/CameraInfo` of the colour camera.
    pub info: String,
}

impl Default for CameraTopics {
    fn default() -> Self {
        Self {
            color: "/camera/color/image_raw".into(),
            depth: "/camera/aligned_depth_to_color/image_raw".into(),
            info: "/camera/color/camera_info".into(),
        }
    }
}

/// One colour/depth pair and the camera's calibration.
#[derive(Debug, Clone)]
pub struct CameraMessages {
    pub color: Image,
    pub depth: Image,
    pub info: CameraInfo,
}

#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error("cannot start the ROS client runtime: {0}")]
    Runtime(std::io::Error),
    #[error("cannot register node {node} with the ROS master at {master}: {detail}; is roscore (or the robot) up and --ros-master right?")]
    Master {
        master: String,
        node: String,
        detail: String,
    },
    #[error("cannot subscribe to {topic}: {detail}")]
    Topic { topic: String, detail: String },
    #[error("no message within {timeout:?} on {}; is the camera driver running and publishing there?", topics.join(", "))]
    Silent {
        topics: Vec<String>,
        timeout: Duration,
    },
    #[error("no colour image on {color} and depth image on {depth} within {max_skew:?} of each other in {timeout:?} (closest pair {closest:?} apart); is the depth aligned to the colour stream?")]
    Unpaired {
        color: String,
        depth: String,
        max_skew: Duration,
        closest: Duration,
        timeout: Duration,
    },
}

fn stamp_ns(img: &Image) -> i128 {
    img.header.stamp.secs as i128 * 1_000_000_000 + img.header.stamp.nsecs as i128
}

/// The latest colour/depth pair within `max_skew`, and the smallest gap seen.
fn best_pair(
    color: &[Image],
    depth: &[Image],
    max_skew: Duration,
) -> (Option<(usize, usize)>, Option<Duration>) {
    let mut best: Option<(usize, usize, i128)> = None;
    let mut closest: Option<u128> = None;
    for (i, c) in color.iter().enumerate() {
        for (j, d) in depth.iter().enumerate() {
            let gap = (stamp_ns(c) - stamp_ns(d)).unsigned_abs();
            closest = Some(closest.map_or(gap, |g| g.min(gap)));
            if gap <= max_skew.as_nanos() {
                let t = stamp_ns(c).min(stamp_ns(d));
                if best.is_none_or(|(_, _, bt)| t > bt) {
                    best = Some((i, j, t));
                }
            }
        }
    }
    (
        best.map(|(i, j, _)| (i, j)),
        closest.map(|g| Duration::from_nanos(g.min(u64::MAX as u128) as u64)),
    )
}

/// Keep this many recent messages per image topic for pairing.
const KEEP: usize = 30;

/// Subscribe to `topics` as node `node_name` and wait (up to `timeout`) for a CameraInfo and a
/// colour/depth pair at most `max_skew` apart.
pub fn receive(
    master_uri: &str,
    node_name: &str,
    topics: &CameraTopics,
    max_skew: Duration,
    timeout: Duration,
) -> Result<CameraMessages, CameraError> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(CameraError::Runtime)?;
    rt.block_on(async {
        let node = roslibrust::ros1::NodeHandle::new(master_uri, node_name)
            .await
            .map_err(|e| CameraError::Master {
                master: master_uri.to_string(),
                node: node_name.to_string(),
                detail: e.to_string(),
            })?;
        let sub_err = |topic: &str, e: String| CameraError::Topic {
            topic: topic.to_string(),
            detail: e,
        };
        let mut color_sub = node
            .subscribe::<Image>(&topics.color, 5)
            .await
            .map_err(|e| sub_err(&topics.color, e.to_string()))?;
        let mut depth_sub = node
            .subscribe::<Image>(&topics.depth, 5)
            .await
            .map_err(|e| sub_err(&topics.depth, e.to_string()))?;
        let mut info_sub = node
            .subscribe::<CameraInfo>(&topics.info, 5)
            .await
            .map_err(|e| sub_err(&topics.info, e.to_string()))?;
        let colors = Arc::new(Mutex::new(Vec::<Image>::new()));
        let depths = Arc::new(Mutex::new(Vec::<Image>::new()));
        let info = Arc::new(Mutex::new(None::<CameraInfo>));
        let push = |store: &Arc<Mutex<Vec<Image>>>, m: Image| {
            if let Ok(mut v) = store.lock() {
                v.push(m);
                if v.len() > KEEP {
                    v.remove(0);
                }
            }
        };
        let (c2, d2, i2) = (colors.clone(), depths.clone(), info.clone());
        let tasks = [
            tokio::spawn(async move {
                while let Some(m) = color_sub.next().await {
                    if let Ok(m) = m {
                        push(&c2, m);
                    }
                }
            }),
            tokio::spawn(async move {
                while let Some(m) = depth_sub.next().await {
                    if let Ok(m) = m {
                        push(&d2, m);
                    }
                }
            }),
            tokio::spawn(async move {
                while let Some(m) = info_sub.next().await {
                    if let (Ok(m), Ok(mut slot)) = (m, i2.lock()) {
                        *slot = Some(m);
                    }
                }
            }),
        ];
        let deadline = tokio::time::Instant::now() + timeout;
        let result = loop {
            {
                let (c, d, i) = (
                    colors.lock().map(|v| v.clone()).unwrap_or_default(),
                    depths.lock().map(|v| v.clone()).unwrap_or_default(),
                    info.lock().map(|v| v.clone()).unwrap_or_default(),
                );
                let (pair, closest) = best_pair(&c, &d, max_skew);
                if let (Some((ci, di)), Some(info)) = (pair, i.clone()) {
                    break Ok(CameraMessages {
                        color: c[ci].clone(),
                        depth: d[di].clone(),
                        info,
                    });
                }
                if tokio::time::Instant::now() >= deadline {
                    let mut silent = Vec::new();
                    if c.is_empty() {
                        silent.push(topics.color.clone());
                    }
                    if d.is_empty() {
                        silent.push(topics.depth.clone());
                    }
                    if i.is_none() {
                        silent.push(topics.info.clone());
                    }
                    break Err(if silent.is_empty() {
                        CameraError::Unpaired {
                            color: topics.color.clone(),
                            depth: topics.depth.clone(),
                            max_skew,
                            closest: closest.unwrap_or_default(),
                            timeout,
                        }
                    } else {
                        CameraError::Silent {
                            topics: silent,
                            timeout,
                        }
                    });
                }
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        };
        for t in &tasks {
            t.abort();
        }
        result
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use roslibrust::RosMessageType;

    fn img(secs: i32, nsecs: i32) -> Image {
        let mut i = Image::default();
        i.header.stamp.secs = secs;
        i.header.stamp.nsecs = nsecs;
        i
    }

    #[test]
    fn camera_messages_carry_the_published_md5_sums() {
        assert_eq!(
            Image::DESCRIPTION.md5sum,
            "060021388200f6f0f447d0fcd9c64743"
        );
        assert_eq!(
            CameraInfo::DESCRIPTION.md5sum,
            "c9a58c1b0b154e0e6da7578cb991d214"
        );
    }

    #[test]
    fn pairs_the_latest_images_within_the_skew() {
        let c = [img(10, 0), img(11, 0), img(12, 0)];
        let d = [
            img(10, 20_000_000),
            img(11, 900_000_000),
            img(12, 30_000_000),
        ];
        let (p, closest) = best_pair(&c, &d, Duration::from_millis(50));
        assert_eq!(p, Some((2, 2)));
        assert_eq!(closest, Some(Duration::from_millis(20)));
        let (p, _) = best_pair(&c[..2], &d[1..2], Duration::from_millis(50));
        assert_eq!(p, None);
    }
}
