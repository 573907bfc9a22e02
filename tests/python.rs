//! The Python package (`python/`): built by pip into a virtual environment under `target/`
//! (rebuilt only when its sources or the library's change) and tested there with pytest against
//! this build's command line. Under `CI=true` a machine that cannot build it fails the test.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every file under `dir`, sorted.
fn files_under(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
    paths.sort();
    for path in paths {
        if path.is_dir() {
            files_under(&path, out);
        } else {
            out.push(path);
        }
    }
}

/// The BLAKE3 of what the package is built from: its crate, the library crate and the lock file.
fn sources_hash() -> String {
    let root = root();
    let mut files = Vec::new();
    for dir in ["python/src", "src"] {
        files_under(&root.join(dir), &mut files);
    }
    for file in [
        "python/Cargo.toml",
        "python/pyproject.toml",
        "python/quatrace.pyi",
        "Cargo.toml",
        "Cargo.lock",
    ] {
        files.push(root.join(file));
    }
    let mut hasher = blake3::Hasher::new();
    for file in files {
        hasher.update(file.to_string_lossy().as_bytes());
        hasher.update(&std::fs::read(&file).unwrap_or_default());
    }
    hasher.finalize().to_hex().to_string()
}

/// Runs `command`, or says why it could not.
fn run(command: &mut Command) -> Result<String, String> {
    let shown = format!("{command:?}");
    let out = command.output().map_err(|e| format!("{shown}: {e}"))?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if out.status.success() {
        Ok(text)
    } else {
        Err(format!("{shown} failed ({}):\n{text}", out.status))
    }
}

/// The virtual environment under `target/`, made (with maturin, numpy and pytest) if it is not
/// there yet; `Err` if this machine has no Python that makes one.
fn virtual_environment() -> Result<PathBuf, String> {
    let venv = root().join("target/python-venv");
    let python = venv.join("bin/python");
    if !python.exists() {
        run(Command::new("python3").args(["-m", "venv"]).arg(&venv))?;
        let packages = ["maturin>=1.7,<2", "numpy>=1.21", "pytest>=7"];
        run(Command::new(&python)
            .args(["-m", "pip", "install", "-q"])
            .args(packages))
        .unwrap_or_else(|why| panic!("{why}"));
    }
    Ok(venv)
}

/// Installs the package into `venv` from the current sources, unless it already is.
fn install_package(venv: &Path) {
    let root = root();
    let stamp = venv.join("quatrace-sources.blake3");
    let hash = sources_hash();
    if std::fs::read_to_string(&stamp).ok().as_deref() == Some(hash.as_str()) {
        return;
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    let mut search = vec![venv.join("bin")];
    search.extend(std::env::split_paths(&path));
    let pip = [
        "-m",
        "pip",
        "install",
        "-q",
        "--no-build-isolation",
        "--force-reinstall",
    ];
    run(Command::new(venv.join("bin/python"))
        .args(pip)
        .args(["--no-deps"])
        .arg(root.join("python"))
        // maturin from the environment; its own target folder, as this test's cargo holds the
        // lock of target/release.
        .env("PATH", std::env::join_paths(search).expect("PATH entries"))
        .env("CARGO_TARGET_DIR", root.join("target/python-build")))
    .unwrap_or_else(|why| panic!("{why}"));
    std::fs::write(&stamp, hash).unwrap_or_else(|e| panic!("{}: {e}", stamp.display()));
}

#[test]
fn the_python_package_passes_its_pytest_suite() {
    let venv = match virtual_environment() {
        Ok(venv) => venv,
        Err(why) if std::env::var("CI").as_deref() == Ok("true") => {
            panic!("no Python here to build the package with: {why}")
        }
        Err(why) => {
            eprintln!(
                "skipped (not under CI=true): no Python here to build the package with: {why}"
            );
            return;
        }
    };
    install_package(&venv);
    let python = venv.join("bin/python");
    let out = Command::new(&python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(root().join("python/tests"))
        .env("QUATRACE_BIN", env!("CARGO_BIN_EXE_quatrace"))
        .current_dir(root().join("target"))
        .output()
        .expect("the virtual environment's Python runs");
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{report}");
    assert!(out.status.success(), "pytest failed:\n{report}");
    assert!(report.contains(" passed"), "{report}");
}
