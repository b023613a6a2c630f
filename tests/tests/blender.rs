//! The Blender add-on (clients/blender) in a real Blender against `meshpad serve`: its zip
//! is built (gRPC vendored), installed and enabled as Blender's add-on installer does, and
//! `clients/blender/tests/check_addon.py` generates, renders the sketch, erases it with
//! Blender's image API and edits the object in place, comparing polygons and vertex
//! positions with the server's answer.
//!
//! Blender is PyPI's `bpy` (4.2) in the virtual environment `.ci/run` makes at
//! [`BPY_VENV`] (or the Python `MESHPAD_BPY_PYTHON` names). Debian's `blender` (3.4, the
//! oldest the add-on supports) is checked too where it is installed, and with `xvfb-run`
//! also the operators' UI path (`check_modal.py`: a worker thread and a modal operator).
//! Without them the tests say why and pass, unless `MESHPAD_REQUIRE_BLENDER=1` (as in CI,
//! where `.ci/run` installs all three). `check_no_numpy.py` runs the add-on in both with numpy
//! made unimportable (Debian's Blender has none), against a stand-in orchestrator.

use std::path::{Path, PathBuf};
use std::process::Command;

use meshpad_e2e::{repo, Serve};

/// Where `.ci/run` installs `bpy==4.2.0`.
const BPY_VENV: &str = "/opt/meshpad-bpy/venv-4.2.0";

fn required() -> bool {
    std::env::var("MESHPAD_REQUIRE_BLENDER").as_deref() == Ok("1")
}

/// The Python with `bpy`, if there is one.
fn bpy_python() -> Option<PathBuf> {
    let python = std::env::var_os("MESHPAD_BPY_PYTHON")
        .map_or_else(|| Path::new(BPY_VENV).join("bin/python"), PathBuf::from);
    let ok = Command::new(&python)
        .args(["-c", "import bpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(python);
    }
    assert!(
        !required(),
        "MESHPAD_REQUIRE_BLENDER=1 but {} has no bpy (.ci/run installs it)",
        python.display()
    );
    eprintln!("skipped: {} has no bpy", python.display());
    None
}

/// `major.minor` of an interpreter (or of Blender's, from `blender --python-expr`).
fn python_version(cmd: &mut Command) -> String {
    let o = cmd.output().expect("the Python runs");
    let text = String::from_utf8_lossy(&o.stdout);
    text.lines()
        .find_map(|l| l.strip_prefix("PY "))
        .unwrap_or_else(|| panic!("no version in {text}"))
        .trim()
        .to_owned()
}

/// The add-on's zip for one Python version, built into `dir`.
fn build_zip(dir: &Path, python: &str) -> PathBuf {
    let zip = dir.join("meshpad_blender.zip");
    let o = Command::new("python3")
        .arg(repo().join("clients/blender/build_zip.py"))
        .args(["--python", python, "-o"])
        .arg(&zip)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "build_zip.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    zip
}

/// A fresh folder under target/tmp/e2e.
fn scratch(name: &str) -> PathBuf {
    let dir = repo().join("target/tmp/e2e").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs check_addon.py (through `cmd`, which ends where the script's arguments go) and
/// asserts it says ok.
fn check_addon(mut cmd: Command, dir: &Path, zip: &Path, serve: &Serve) {
    let o = cmd
        .arg("--zip")
        .arg(zip)
        .arg("--sketch")
        .arg(repo().join("examples/sketches/chair.png"))
        .arg("--out")
        .arg(dir.join("out"))
        .env("MESHPAD_SERVER", &serve.target)
        // The add-on is installed here, not in the user's Blender folders.
        .env("BLENDER_USER_SCRIPTS", dir.join("scripts"))
        .env("BLENDER_USER_CONFIG", dir.join("config"))
        .current_dir(dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && stdout.contains("{\"ok\": true"),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        o.status.code()
    );
    eprintln!("{}", stdout.lines().last().unwrap_or(""));
}

fn script() -> PathBuf {
    repo().join("clients/blender/tests/check_addon.py")
}

/// Whether `cmd arg` runs (`--version`, `--help`); where it does not, says so (and fails
/// under `MESHPAD_REQUIRE_BLENDER=1`).
fn found(cmd: &str, arg: &str) -> bool {
    let ok = Command::new(cmd)
        .arg(arg)
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        ok || !required(),
        "MESHPAD_REQUIRE_BLENDER=1 but `{cmd} {arg}` does not run (.ci/run installs it)"
    );
    if !ok {
        eprintln!("skipped: no `{cmd}` (apt-get install blender python3-numpy xvfb xauth)");
    }
    ok
}

#[test]
fn the_addon_generates_and_edits_in_bpy() {
    let Some(python) = bpy_python() else {
        return;
    };
    let dir = scratch("blender-bpy");
    let version = python_version(
        Command::new(&python).args(["-c", "import sys; print('PY %d.%d' % sys.version_info[:2])"]),
    );
    let zip = build_zip(&dir, &version);
    let serve = Serve::start().unwrap();
    let mut cmd = Command::new(&python);
    cmd.arg(script());
    check_addon(cmd, &dir, &zip, &serve);
}

/// Runs check_no_numpy.py (through `cmd`, which ends where the script's arguments go):
/// the add-on with numpy unimportable, against a stand-in orchestrator in the same process.
fn check_no_numpy(mut cmd: Command, dir: &Path, zip: &Path) {
    let o = cmd
        .arg("--zip")
        .arg(zip)
        .arg("--out")
        .arg(dir.join("out-no-numpy"))
        .env("BLENDER_USER_SCRIPTS", dir.join("scripts-no-numpy"))
        .env("BLENDER_USER_CONFIG", dir.join("config-no-numpy"))
        .env_remove("MESHPAD_SERVER")
        .current_dir(dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && stdout.contains("{\"ok\": true"),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        o.status.code()
    );
    eprintln!("{}", stdout.lines().last().unwrap_or(""));
}

fn no_numpy_script() -> PathBuf {
    repo().join("clients/blender/tests/check_no_numpy.py")
}

#[test]
fn the_addon_works_without_numpy_in_bpy() {
    // Debian's Blender has no numpy: the add-on must enable and work without it.
    let Some(python) = bpy_python() else {
        return;
    };
    let dir = scratch("blender-bpy-no-numpy");
    let version = python_version(
        Command::new(&python).args(["-c", "import sys; print('PY %d.%d' % sys.version_info[:2])"]),
    );
    let zip = build_zip(&dir, &version);
    let mut cmd = Command::new(&python);
    cmd.arg(no_numpy_script());
    check_no_numpy(cmd, &dir, &zip);
}

#[test]
fn the_addon_works_without_numpy_in_debians_blender() {
    if !found("blender", "--version") {
        return;
    }
    let blender = || {
        let mut c = Command::new("blender");
        c.args(["-b", "--factory-startup", "--python-exit-code", "1"]);
        c
    };
    let dir = scratch("blender-debian-no-numpy");
    let version = python_version(blender().args([
        "--python-expr",
        "import sys; print('PY %d.%d' % sys.version_info[:2])",
    ]));
    let zip = build_zip(&dir, &version);
    let mut cmd = blender();
    cmd.arg("-P").arg(no_numpy_script()).arg("--");
    check_no_numpy(cmd, &dir, &zip);
}

#[test]
fn the_addon_generates_and_edits_in_debians_blender() {
    if !found("blender", "--version") {
        return;
    }
    let blender = || {
        let mut c = Command::new("blender");
        c.args(["-b", "--factory-startup", "--python-exit-code", "1"]);
        c
    };
    let dir = scratch("blender-debian");
    let version = python_version(blender().args([
        "--python-expr",
        "import sys; print('PY %d.%d' % sys.version_info[:2])",
    ]));
    let zip = build_zip(&dir, &version);
    let serve = Serve::start().unwrap();
    let mut cmd = blender();
    cmd.arg("-P").arg(script()).arg("--");
    check_addon(cmd, &dir, &zip, &serve);
}

#[test]
fn the_addon_works_from_blenders_ui_without_blocking_it() {
    if !found("blender", "--version") || !found("xvfb-run", "--help") {
        return;
    }
    let dir = scratch("blender-ui");
    let version = python_version(Command::new("blender").args([
        "-b",
        "--factory-startup",
        "--python-expr",
        "import sys; print('PY %d.%d' % sys.version_info[:2])",
    ]));
    let zip = build_zip(&dir, &version);
    let serve = Serve::start().unwrap();
    let o = Command::new("xvfb-run")
        .args([
            "-a",
            "-s",
            "-screen 0 1280x720x24",
            "blender",
            "--factory-startup",
        ])
        .arg("-P")
        .arg(repo().join("clients/blender/tests/check_modal.py"))
        .arg("--")
        .arg("--zip")
        .arg(&zip)
        .arg("--sketch")
        .arg(repo().join("examples/sketches/chair.png"))
        .env("MESHPAD_SERVER", &serve.target)
        .env("BLENDER_USER_SCRIPTS", dir.join("scripts"))
        .env("BLENDER_USER_CONFIG", dir.join("config"))
        .current_dir(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && stdout.contains("{\"ok\": true"),
        "exit {:?}\nstdout: {stdout}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
}
