//! Helpers the daemon's process tests share.

#![allow(clippy::unwrap_used, dead_code)]

use std::process::Child;
use std::time::{Duration, Instant};

/// Waits for `child` to exit, killing it and failing after `seconds`.
pub fn wait_exit(child: &mut Child, seconds: u64) -> std::process::ExitStatus {
    let deadline = Instant::now() + Duration::from_secs(seconds);
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("process did not exit within {seconds} s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
