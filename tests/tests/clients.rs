//! Clients of the running services written with other stacks: the Python client generated
//! from the proto (grpcio), from the checkout and installed by pip into a fresh virtual
//! environment, and the `meshpad` command in client mode, whose files must be the in-process
//! command's files for the same seed.

use std::path::Path;
use std::process::Command;

use meshpad_e2e::{binary, free_port, repo, Cluster, Flags, Serve};

/// `clients/python/e2e_check.py` run by `python` (with interpreter options `python_args`)
/// against `target`, with `check_args`; panics unless it says ok.
fn e2e_check(python: &Path, python_args: &[&str], target: &str, check_args: &[&str], cwd: &Path) {
    let out = Command::new(python)
        .args(python_args)
        .arg(repo().join("clients/python/e2e_check.py"))
        .args(["--target", target])
        .args(check_args)
        .arg("--sketch")
        .arg(repo().join("examples/sketches/chair.png"))
        .args(["--import-file", "/usr/share/assimp/models/PLY/cube.ply"])
        .current_dir(cwd)
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Exit 3 means grpcio, numpy or Pillow is missing: `pip install -r
    // clients/python/requirements.txt` (.ci/run does) — a failure here, not a skip.
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        out.status.code()
    );
    assert!(stdout.contains("\"ok\": true"), "{stdout}");
    eprintln!("{stdout}");
}

#[test]
fn the_python_client_drives_the_api() {
    // One call admitted at a time and none queued, so the client's asyncio calls at once are
    // refused with RetryInfo and its Retry gets them all served.
    let cluster = Cluster::start(
        "python",
        Flags {
            orchestrator: ["--max-concurrent", "1", "--max-queue", "0"]
                .map(String::from)
                .to_vec(),
            ..Flags::default()
        },
    )
    .unwrap();
    let target = cluster
        .orchestrator
        .url
        .trim_start_matches("http://")
        .to_owned();
    e2e_check(Path::new("python3"), &[], &target, &["--overload"], &repo());
}

#[test]
fn pip_installs_the_python_client_into_a_fresh_venv_and_it_drives_serve() {
    let venv = repo().join("target/tmp/e2e/pip-venv");
    let _ = std::fs::remove_dir_all(&venv);
    ok(&Command::new("python3")
        .args(["-m", "venv"])
        .arg(&venv)
        .output()
        .unwrap());
    let python = venv.join("bin/python");
    ok(&Command::new(&python)
        .args(["-m", "pip", "install", "-q", "--disable-pip-version-check"])
        .arg(repo().join("clients/python"))
        .output()
        .unwrap());
    let serve = Serve::start().unwrap();
    // `-P` and a working directory outside the checkout: the installed package is what
    // imports (e2e_check.py checks where it came from).
    e2e_check(&python, &["-P"], &serve.target, &["--installed"], &venv);
}

#[test]
fn the_python_clients_unit_tests_pass() {
    // No server: the requests the calls build, the results they read, the blocking and
    // asyncio clients' agreement and the wire layer without numpy (clients/python/tests).
    ok(&Command::new("python3")
        .args(["-m", "unittest", "discover", "-s"])
        .arg(repo().join("clients/python/tests"))
        .current_dir(repo())
        .output()
        .unwrap());
}

#[test]
fn the_committed_python_modules_are_what_the_protos_generate() {
    let out = repo().join("target/tmp/e2e/python-gen");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();
    // grpcio-tools at the version of clients/python/requirements.txt (.ci/run installs it).
    ok(&Command::new("bash")
        .arg(repo().join("clients/python/generate.sh"))
        .arg(&out)
        .output()
        .unwrap());
    let committed = repo().join("clients/python/meshpad_client/_gen");
    let files = |root: &Path| {
        let mut v = Vec::new();
        let mut stack = vec![root.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    if p.file_name().is_some_and(|n| n != "__pycache__") {
                        stack.push(p);
                    }
                } else {
                    v.push(p.strip_prefix(root).unwrap().to_path_buf());
                }
            }
        }
        v.sort();
        v
    };
    let want = files(&out);
    assert_eq!(
        files(&committed),
        want,
        "run clients/python/generate.sh and commit meshpad_client/_gen"
    );
    for f in want {
        assert!(
            std::fs::read(out.join(&f)).unwrap() == std::fs::read(committed.join(&f)).unwrap(),
            "{} differs from what the protos generate: run clients/python/generate.sh",
            f.display()
        );
    }
}

fn meshpad(args: &[&str]) -> std::process::Output {
    Command::new(binary("meshpad").unwrap())
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap()
}

fn ok(o: &std::process::Output) {
    assert!(
        o.status.success(),
        "exit {:?}: {}{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn the_cli_as_a_client_writes_what_it_writes_in_process() {
    let cluster = Cluster::start("cli", Flags::default()).unwrap();
    let url = cluster.orchestrator.url.clone();
    let dir = cluster.dir.clone();
    let p = |name: &str| dir.join(name).display().to_string();
    let common = [
        "--view",
        "top-front-left",
        "--seed",
        "4",
        "--candidates",
        "2",
        "--threads",
        "1",
    ];

    let mut local: Vec<&str> = vec!["generate", "examples/sketches/chair.png", "-o"];
    let (lg, rg) = (p("local.glb"), p("remote.glb"));
    let (ls, rs) = (p("local.png"), p("remote.png"));
    local.extend([lg.as_str(), "--sketch-out", ls.as_str()]);
    local.extend(common);
    ok(&meshpad(&local));
    let mut remote: Vec<&str> = vec!["generate", "examples/sketches/chair.png", "-o"];
    remote.extend([
        rg.as_str(),
        "--sketch-out",
        rs.as_str(),
        "--server",
        url.as_str(),
    ]);
    remote.extend(common);
    ok(&meshpad(&remote));
    let read = |f: &str| std::fs::read(Path::new(f)).unwrap();
    assert_eq!(read(&lg), read(&rg), "the meshes differ");
    assert_eq!(read(&ls), read(&rs), "the sketches differ");

    // An edit of that mesh both ways, the old sketch the one just written.
    let (le, re) = (p("local-edit.glb"), p("remote-edit.glb"));
    let chair = repo()
        .join("examples/sketches/table.png")
        .display()
        .to_string();
    for (out, server) in [(&le, None), (&re, Some(url.as_str()))] {
        let mut a = vec![
            "edit",
            lg.as_str(),
            "--old",
            ls.as_str(),
            "--new",
            chair.as_str(),
            "-o",
            out.as_str(),
        ];
        a.extend(common);
        if let Some(s) = server {
            a.extend(["--server", s]);
        }
        ok(&meshpad(&a));
    }
    assert_eq!(read(&le), read(&re), "the edits differ");

    // --stream, through GenerateStream / EditStream and in process: the same files, the
    // faces counted on stderr as they came.
    let (sg, lsg, se) = (p("stream.glb"), p("local-stream.glb"), p("stream-edit.glb"));
    let runs: [(Vec<&str>, &str, &str); 3] = [
        (
            vec!["generate", "examples/sketches/chair.png", "--server", &url],
            &sg,
            &lg,
        ),
        (vec!["generate", "examples/sketches/chair.png"], &lsg, &lg),
        (
            vec!["edit", &lg, "--old", &ls, "--new", &chair, "--server", &url],
            &se,
            &re,
        ),
    ];
    for (mut a, out, want) in runs {
        a.extend(["--stream", "-o", out]);
        a.extend(common);
        let o = meshpad(&a);
        ok(&o);
        assert_eq!(read(out), read(want), "{a:?} wrote another mesh");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains(" faces  (") && err.contains("streamed: first faces after"),
            "{a:?} printed no faces as they came:\n{err}"
        );
    }

    ok(&meshpad(&["health", "--server", &url]));

    // Exit codes: 2 for what the server calls INVALID_ARGUMENT, 3 when it cannot be reached.
    let broken = p("broken.png");
    std::fs::write(&broken, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let o = meshpad(&[
        "generate",
        &broken,
        "--view",
        "top-left",
        "-o",
        &p("x.glb"),
        "--server",
        &url,
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("sketch.png"));
    let nowhere = format!("http://127.0.0.1:{}", free_port().unwrap());
    let o = meshpad(&[
        "generate",
        "examples/sketches/chair.png",
        "--view",
        "top-left",
        "-o",
        &p("y.glb"),
        "--server",
        &nowhere,
    ]);
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = meshpad(&["health", "--server", &nowhere]);
    assert_eq!(o.status.code(), Some(3));
}

#[test]
fn serve_reports_ready_and_drains_on_sigterm() {
    let mut serve = Serve::start().unwrap();
    for name in [
        "addition http://127.0.0.1:",
        "deletion http://127.0.0.1:",
        "orchestrator http://",
    ] {
        assert!(
            serve.lines.iter().any(|l| l.starts_with(name)),
            "{name} not listed: {:?}",
            serve.lines
        );
    }
    ok(&meshpad(&[
        "health",
        "--server",
        &format!("http://{}", serve.target),
    ]));
    assert!(Command::new("kill")
        .args(["-TERM", &serve.pid().to_string()])
        .status()
        .unwrap()
        .success());
    let status = serve.wait().unwrap();
    assert!(status.success(), "{status}");
}

#[test]
fn the_demo_runs_the_edit_loop_through_the_api() {
    let dir = repo().join("target/tmp/e2e/demo");
    let _ = std::fs::remove_dir_all(&dir);
    let o = meshpad(&[
        "demo",
        "--out",
        &dir.display().to_string(),
        "--threads",
        "1",
    ]);
    ok(&o);
    let stdout = String::from_utf8_lossy(&o.stdout);
    for (step, sent) in [
        ("1-generate", &["input"][..]),
        ("2-erase", &["old", "new"][..]),
        ("3-draw", &["old", "new"][..]),
    ] {
        assert!(stdout.contains(&format!("{step}: ")), "{stdout}");
        let sent = sent.iter().map(|s| format!("-sent-{s}.png"));
        for suffix in [".glb", "-sketch.png", "-preview.png"]
            .map(str::to_owned)
            .into_iter()
            .chain(sent)
        {
            let f = dir.join(format!("{step}{suffix}"));
            assert!(
                std::fs::metadata(&f).is_ok_and(|m| m.len() > 0),
                "{} missing",
                f.display()
            );
        }
    }
    // The sketches an edit sent differ: strokes were erased, then drawn.
    let read = |f: &str| std::fs::read(dir.join(f)).unwrap();
    assert_ne!(read("2-erase-sent-old.png"), read("2-erase-sent-new.png"));
    assert_ne!(read("3-draw-sent-old.png"), read("3-draw-sent-new.png"));
    // The erase step read the sketch the generation returned.
    assert_eq!(read("2-erase-sent-old.png"), read("1-generate-sketch.png"));
    // One picture of the run: a row of three 256-pixel tiles per step, 8 pixels apart.
    let run = image::load_from_memory(&read("run.png")).unwrap();
    assert_eq!((run.width(), run.height()), (3 * 256 + 16, 3 * 256 + 16));
}
