//! Packs `linkavoid.fmu` (FMI 2.0) and `linkavoid-fmi3.fmu` (FMI 3.0) from the shared library
//! built next to this program, with the robot file in `resources/`.
//!
//! ```text
//! cargo run --release -p linkavoid-fmu --bin pack-fmu -- --out target/fmu
//! ```
//!
//! The options are those of [`USAGE`] (`pack-fmu --help` prints it).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{SystemTime, UNIX_EPOCH};

use linkavoid_fmu::instance::load_robot;
use linkavoid_fmu::model_description::FmiVersion;
use linkavoid_fmu::pack::{fmu_entries, timestamps, write_zip};
use linkavoid_fmu::variables::{Layout, Table};

/// What `--help` prints: every option.
const USAGE: &str = "\
usage: pack-fmu [--out DIR] [--lib PATH] [--urdf PATH] [--tip LINK] [--obstacles N]
                [--resources DIR] [--strip] [--binary PLATFORM=PATH]...

Writes DIR/linkavoid.fmu (FMI 2.0) and DIR/linkavoid-fmi3.fmu (FMI 3.0) for the robot of
--urdf: q and qdot have as many elements as its chain from the root to --tip has joints, the
obstacle table --obstacles rows. Without options: the iiwa14 with 16 obstacles.

  --out DIR               where to write the FMUs (default: target/fmu)
  --lib PATH              the Linux x86-64 library to pack (default: build it with cargo, in
                          this program's profile and target folder, and take it from there)
  --urdf PATH             the robot file, shipped in resources/ and robot_file's start value
                          (default: urdf/iiwa14.urdf of the workspace)
  --tip LINK              the robot's end-effector link (default: the only leaf of its tree)
  --obstacles N           rows of the obstacle table (default: 16)
  --resources DIR         ship all of DIR in resources/ (the robot file and its meshes, which
                          are then found as they are beside the file); --urdf must be in DIR
  --strip                 pack a copy of the library without debug information (binutils'
                          strip --strip-debug): worth it for a library built with debug info;
                          the release profile has none (2.49 MB -> 2.42 MB)
  --binary PLATFORM=PATH  merge a library built for another platform (repeatable), PLATFORM an
                          FMI 3.0 platform tuple such as x86_64-windows; the FMI 2.0 archive
                          gets it under the matching FMI 2.0 folder (win64)
  -h, --help              print this help
";

fn fmi2_platform(tuple: &str) -> Option<&'static str> {
    Some(match tuple {
        "x86_64-linux" => "linux64",
        "x86-linux" => "linux32",
        "x86_64-windows" => "win64",
        "x86-windows" => "win32",
        "x86_64-darwin" | "aarch64-darwin" => "darwin64",
        _ => return None,
    })
}

/// Builds the cdylib in the profile and target folder this program was built in (a bin target
/// does not make cargo build the library's cdylib) and returns its path.
fn build_library() -> Result<PathBuf, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot find this executable: {e}"))?;
    let dir = exe.parent().ok_or("this executable has no folder")?;
    let profile = dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("release");
    let target_dir = dir
        .parent()
        .ok_or("this executable is not in a cargo target folder")?;
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = std::process::Command::new(&cargo);
    cmd.args(["build", "--quiet", "-p", "linkavoid-fmu", "--lib"])
        .arg("--manifest-path")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"))
        .env("CARGO_TARGET_DIR", target_dir);
    match profile {
        "release" => {
            cmd.arg("--release");
        }
        "debug" => {}
        other => {
            cmd.args(["--profile", other]);
        }
    }
    let status = cmd.status().map_err(|e| format!("{cargo}: {e}"))?;
    if !status.success() {
        return Err(format!("building the library failed ({status})"));
    }
    Ok(dir.join("liblinkavoid_fmu.so"))
}

/// The library without its debug information (`strip --strip-debug` on a copy), for a library
/// built with debug information (`CARGO_PROFILE_RELEASE_DEBUG=1`, or `--lib` from elsewhere).
fn stripped(lib: &Path, out: &Path) -> Result<Vec<u8>, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let copy = out.join(".linkavoid-stripped.so");
    std::fs::copy(lib, &copy).map_err(|e| format!("{}: {e}", lib.display()))?;
    let status = std::process::Command::new("strip")
        .arg("--strip-debug")
        .arg(&copy)
        .status()
        .map_err(|e| format!("--strip needs the strip program (binutils): {e}"))?;
    let bytes = std::fs::read(&copy).map_err(|e| format!("{}: {e}", copy.display()));
    let _ = std::fs::remove_file(&copy);
    if !status.success() {
        return Err(format!("strip failed ({status})"));
    }
    bytes
}

/// `path` (relative) with `/` separators, as archive entries name files.
fn archive_path(path: &Path) -> Result<String, String> {
    let parts: Option<Vec<&str>> = path.components().map(|c| c.as_os_str().to_str()).collect();
    parts
        .map(|p| p.join("/"))
        .ok_or(format!("{}: not a UTF-8 path", path.display()))
}

/// Every regular file under `dir` as (path relative to `dir`, bytes), in a stable order.
fn files_under(dir: &Path) -> Result<Vec<(String, Vec<u8>)>, String> {
    let mut files = Vec::new();
    let mut folders = vec![dir.to_path_buf()];
    while let Some(folder) = folders.pop() {
        let entries =
            std::fs::read_dir(&folder).map_err(|e| format!("{}: {e}", folder.display()))?;
        for entry in entries {
            let path = entry
                .map_err(|e| format!("{}: {e}", folder.display()))?
                .path();
            let kind = std::fs::metadata(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            if kind.is_dir() {
                folders.push(path);
            } else if kind.is_file() {
                let name = archive_path(path.strip_prefix(dir).expect("listed under dir"))?;
                let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
                files.push((name, bytes));
            }
        }
    }
    files.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(files)
}

fn run() -> Result<(), String> {
    let mut out = PathBuf::from("target/fmu");
    let mut lib: Option<PathBuf> = None;
    let mut urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../urdf/iiwa14.urdf");
    let mut extra: Vec<(String, PathBuf)> = Vec::new();
    let mut strip = false;
    let mut tip: Option<String> = None;
    let mut obstacles = linkavoid_fmu::variables::MAX_OBSTACLES;
    let mut resources_dir: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--out" => out = PathBuf::from(value()?),
            "--lib" => lib = Some(PathBuf::from(value()?)),
            "--urdf" => urdf = PathBuf::from(value()?),
            "--strip" => strip = true,
            "--tip" => tip = Some(value()?),
            "--obstacles" => {
                let v = value()?;
                obstacles = v
                    .parse()
                    .ok()
                    .filter(|&n: &usize| n > 0)
                    .ok_or(format!("--obstacles wants a positive integer, got {v}"))?;
            }
            "--resources" => resources_dir = Some(PathBuf::from(value()?)),
            "--binary" => {
                let v = value()?;
                let (platform, path) = v
                    .split_once('=')
                    .ok_or(format!("--binary wants PLATFORM=PATH, got {v}"))?;
                extra.push((platform.to_string(), PathBuf::from(path)));
            }
            "-h" | "--help" => {
                print!("{USAGE}");
                return Ok(());
            }
            other => {
                return Err(format!(
                    "unknown argument {other} (pack-fmu --help lists the options)"
                ))
            }
        }
    }
    let lib = match lib {
        Some(l) => l,
        None => build_library()?,
    };
    let read = |p: &Path| std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()));
    let library = if strip {
        stripped(&lib, &out)?
    } else {
        read(&lib)?
    };
    let (robot_file, resources) = match &resources_dir {
        None => {
            let name = urdf
                .file_name()
                .and_then(|n| n.to_str())
                .ok_or(format!("{}: not a file name", urdf.display()))?
                .to_string();
            let bytes = read(&urdf)?;
            (name.clone(), vec![(name, bytes)])
        }
        Some(dir) => {
            let inside = urdf.strip_prefix(dir).map_err(|_| {
                format!(
                    "--urdf {} is not in --resources {}",
                    urdf.display(),
                    dir.display()
                )
            })?;
            (archive_path(inside)?, files_under(dir)?)
        }
    };
    // The robot decides the joint count; loading it here also proves the tip and the meshes.
    let model = load_robot(&urdf, tip.as_deref())?;
    let layout = Layout {
        joints: model.dof(),
        obstacles,
        robot_file,
        tip_link: tip,
        robot_name: Some(model.name.clone()),
    };
    let table = Table::of(&layout);
    let mut extras = Vec::new();
    for (platform, path) in &extra {
        let file = path
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or(format!("{}: not a file name", path.display()))?;
        let ext = Path::new(file)
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("so");
        let name = format!(
            "{}.{ext}",
            linkavoid_fmu::model_description::MODEL_IDENTIFIER
        );
        extras.push((platform.clone(), name, read(path)?));
    }
    let unix = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_secs())
        });
    let (dos_time, dos_date, iso) = timestamps(unix);
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    for (version, file) in [
        (FmiVersion::V2, "linkavoid.fmu"),
        (FmiVersion::V3, "linkavoid-fmi3.fmu"),
    ] {
        let extra_for_version: Vec<_> = extras
            .iter()
            .map(|(p, n, d)| {
                let folder = match version {
                    FmiVersion::V3 => Some(p.as_str()),
                    FmiVersion::V2 => fmi2_platform(p),
                };
                folder
                    .map(|f| (f.to_string(), n.clone(), d.clone()))
                    .ok_or(format!("no FMI 2.0 platform folder for {p}"))
            })
            .collect::<Result<_, _>>()?;
        let entries = fmu_entries(
            table,
            version,
            &library,
            &resources,
            &extra_for_version,
            &iso,
        );
        let path = out.join(file);
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?,
        );
        write_zip(&mut f, &entries, dos_time, dos_date)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        std::io::Write::flush(&mut f).map_err(|e| format!("{}: {e}", path.display()))?;
        println!("{}", path.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("pack-fmu: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::USAGE;

    #[test]
    fn help_lists_every_option_the_parser_takes() {
        let source = include_str!("pack-fmu.rs");
        let parsed: Vec<&str> = source
            .lines()
            .filter_map(|l| l.trim().strip_prefix('"'))
            .filter_map(|l| l.split_once("\" =>").map(|(opt, _)| opt))
            .flat_map(|opts| opts.split("\" | \""))
            .filter(|opt| opt.starts_with('-'))
            .collect();
        assert!(
            parsed.contains(&"--strip") && parsed.len() == 10,
            "{parsed:?}"
        );
        for option in parsed {
            assert!(USAGE.contains(option), "--help does not list {option}");
        }
    }
}
