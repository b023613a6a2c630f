//! Clients of the running services written with other stacks: the Python client generated
//! from the proto (grpcio), and the `meshpad` command in client mode, whose files must be
//! the in-process command's files for the same seed.

use std::path::Path;
use std::process::Command;

use meshpad_e2e::{binary, free_port, repo, Cluster, Flags};

#[test]
fn the_python_client_drives_the_api() {
    let cluster = Cluster::start("python", Flags::default()).unwrap();
    let target = cluster
        .orchestrator
        .url
        .trim_start_matches("http://")
        .to_owned();
    let out = Command::new("python3")
        .arg(repo().join("clients/python/e2e_check.py"))
        .args(["--target", &target])
        .arg("--sketch")
        .arg(repo().join("examples/sketches/chair.png"))
        .args(["--import-file", "/usr/share/assimp/models/PLY/cube.ply"])
        .output()
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Exit 3 means grpcio is missing: `pip install -r clients/python/requirements.txt`
    // (.ci/run does) — a failure here, not a skip.
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        out.status.code()
    );
    assert!(stdout.contains("\"ok\": true"), "{stdout}");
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
    use std::io::BufRead as _;
    let port = free_port().unwrap();
    let listen = format!("127.0.0.1:{port}");
    let mut child = Command::new(binary("meshpad").unwrap())
        .args(["serve", "--listen", &listen, "--threads", "1"])
        .current_dir(repo())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let mut lines = Vec::new();
    while !lines.iter().any(|l| l == "ready") {
        match rx.recv_timeout(std::time::Duration::from_secs(120)) {
            Ok(l) => lines.push(l),
            Err(e) => {
                let _ = child.kill();
                panic!("no `ready` ({e}); got {lines:?}");
            }
        }
    }
    for name in [
        "addition http://127.0.0.1:",
        "deletion http://127.0.0.1:",
        "orchestrator http://",
    ] {
        assert!(
            lines.iter().any(|l| l.starts_with(name)),
            "{name} not listed: {lines:?}"
        );
    }
    ok(&meshpad(&[
        "health",
        "--server",
        &format!("http://{listen}"),
    ]));
    assert!(Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap()
        .success());
    let status = child.wait().unwrap();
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
