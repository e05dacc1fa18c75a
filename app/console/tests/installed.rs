//! An installed or moved `srt-console` finds its assets: the binary copied out of the build
//! tree (as `cargo install --path app/console` does) runs the console from an unrelated
//! working directory; a binary with an `assets/` directory next to it uses that one over
//! the source tree; `--assets DIR` and `SRT_ASSETS` win over both; a named directory that is
//! not there is a clear error.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The project's `assets/`.
fn project_assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets")
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.path().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// The binary copied to `dir/srt-console`, as an install copies it.
fn install(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let exe = dir.join("srt-console");
    std::fs::copy(env!("CARGO_BIN_EXE_srt-console"), &exe).unwrap();
    exe
}

/// A copy of the project's assets in `dir` whose console configuration names the task
/// `marker`: a console that reads it says so ("the sim backend has no task" and the marker).
fn marked_assets(dir: &Path, marker: &str) -> PathBuf {
    copy_dir(&project_assets(), dir);
    let path = dir.join("config/console.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let marked = text.replacen(
        "task = \"needle_handover\"",
        &format!("task = \"{marker}\""),
        1,
    );
    assert_ne!(text, marked, "console.toml names its default task");
    std::fs::write(&path, marked).unwrap();
    dir.to_path_buf()
}

/// Runs `exe args` in `cwd` (with `SRT_ASSETS` as given); (success, stdout, stderr).
fn run(exe: &Path, cwd: &Path, env: Option<&Path>, args: &[&str]) -> (bool, String, String) {
    let mut command = Command::new(exe);
    command
        .args(args)
        .current_dir(cwd)
        .env("NODEVICE_SELECT", "1")
        .env_remove("SRT_ASSETS");
    if let Some(dir) = env {
        command.env("SRT_ASSETS", dir);
    }
    let out = command.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn an_installed_binary_runs_the_console_from_another_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let exe = install(&tmp.path().join("root/bin"));
    let elsewhere = tmp.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let logs = tmp.path().join("logs");
    let (ok, stdout, stderr) = run(
        &exe,
        &elsewhere,
        None,
        &[
            "--headless",
            "--duration-s",
            "3",
            "--hold-s",
            "1",
            "--task",
            "tissue_lift",
            "--log-dir",
            logs.to_str().unwrap(),
        ],
    );
    assert!(ok, "stdout: {stdout}\nstderr: {stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(report["task"], "tissue_lift", "{report}");
    assert_eq!(report["reached_running"], true, "{report}");
    assert!(logs.read_dir().unwrap().next().is_some(), "no session log");
}

#[test]
fn assets_next_to_the_binary_win_over_the_source_tree_and_the_flag_and_env_over_both() {
    let tmp = tempfile::tempdir().unwrap();
    let moved = tmp.path().join("moved");
    let exe = install(&moved);
    marked_assets(&moved.join("assets"), "beside_the_binary");
    let cwd = tmp.path();
    let headless = ["headless", "--duration-s", "1"];

    // Next to the binary.
    let (ok, _, stderr) = run(&exe, cwd, None, &headless);
    assert!(!ok);
    assert!(
        stderr.contains("has no task `beside_the_binary`"),
        "{stderr}"
    );

    // SRT_ASSETS over that.
    let env = marked_assets(&tmp.path().join("env_assets"), "from_the_environment");
    let (ok, _, stderr) = run(&exe, cwd, Some(&env), &headless);
    assert!(!ok);
    assert!(
        stderr.contains("has no task `from_the_environment`"),
        "{stderr}"
    );

    // --assets over both.
    let flag = marked_assets(&tmp.path().join("flag_assets"), "from_the_flag");
    let mut args = vec!["--assets", flag.to_str().unwrap()];
    args.extend(headless);
    let (ok, _, stderr) = run(&exe, cwd, Some(&env), &args);
    assert!(!ok);
    assert!(stderr.contains("has no task `from_the_flag`"), "{stderr}");

    // A named directory that is not there: said at once, with the path.
    let missing = tmp.path().join("no_such_assets");
    let (ok, _, stderr) = run(
        &exe,
        cwd,
        None,
        &["--assets", missing.to_str().unwrap(), "headless"],
    );
    assert!(!ok);
    assert!(
        stderr.contains(&format!(
            "the asset directory {} (from the --assets flag) is not a directory",
            missing.display()
        )),
        "{stderr}"
    );
}
