//! `rvipe run --live` answers `rvipe query --live` over iceoryx2 while it tracks: first
//! "no map yet", then, once keyframes were fused, hits from the growing map.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_ipc::query::QueryClient;
use std::process::{Command, Stdio};
use std::time::Duration;

#[test]
fn a_running_pipeline_answers_queries() {
    let prefix = format!("rvipe-live-test-{}", std::process::id());
    let out = std::env::temp_dir().join(&prefix);
    let mut child = Command::new(env!("CARGO_BIN_EXE_rvipe"))
        .args([
            "run",
            "--input",
            "sim:static_xyz:320x240",
            "--frames",
            "400",
        ])
        // Small keyframe steps: keyframes leave the 25-keyframe window, and are fused,
        // well before the run ends.
        .args(["--keyframe-flow", "0.5", "--live", &prefix, "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut client = QueryClient::create(&prefix).unwrap();
    let (mut early_error, mut hits) = (false, None);
    let request = br#"{"text": "chair", "top_k": 3}"#;
    while child.try_wait().unwrap().is_none() {
        // A request sent before the server exists is lost: ask again after a second.
        if let Some(reply) = client.ask(request, Duration::from_secs(1)).unwrap() {
            let json: serde_json::Value = serde_json::from_slice(&reply).unwrap();
            match json.get("error") {
                Some(e) => {
                    assert!(e.as_str().unwrap().contains("no map yet"), "{json}");
                    early_error = true;
                }
                None => {
                    assert_eq!(json["live"], true);
                    if !json["hits"].as_array().unwrap().is_empty() {
                        hits = Some(json);
                        break;
                    }
                }
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let _ = child.kill();
    let _ = child.wait();
    let _ = std::fs::remove_dir_all(&out);
    assert!(
        early_error,
        "the first queries come before any keyframe was fused"
    );
    let hits = hits.expect("a live answer with hits before the run ended");
    assert!(hits["fused_keyframes"].as_u64().unwrap() >= 1);
    assert!(hits["hits"][0]["score"].as_f64().unwrap() > 0.9);
}
