//! The URDF loader against hostile descriptions, each through the real loader: XML nested
//! 100,000 deep used to overflow the stack and abort; `<limit velocity="-5">` or `"nan"` was
//! read as no speed limit; a cycle of links not connected to the root was accepted; a FIFO named
//! as a mesh blocked the load for ever; a mesh of a million triangles took 39 s and 745 MB (and
//! 600,000 points on a hull take parry 80 s);
//! 20,000 leaves took 35 s and printed a 200 KB error line; `../` and absolute mesh paths read
//! anything (`/dev/zero` until memory ran out). Each is now refused with a short error line
//! that names the cause and the documented limit. A seeded byte-mutation fuzz over the loader
//! closes the file.

mod common;

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::{fixture, fixture_options, workspace, Rng};
use linkavoid::urdf::{
    MAX_HULL_POINTS, MAX_LINKS, MAX_MESH_BYTES, MAX_MESH_TRIANGLES, MAX_MODEL_HULL_POINTS,
    MAX_XML_DEPTH,
};
use linkavoid::{Error, RobotModel, UrdfOptions};

/// A one-joint robot whose child link has the given collision element and joint limit.
fn robot(collision: &str, limit: &str) -> String {
    format!(
        r#"<robot name="r">
  <link name="base"/>
  <link name="arm"><collision>{collision}</collision></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/>{limit}</joint>
</robot>"#
    )
}

const SPHERE: &str = "<geometry><sphere radius=\"0.1\"/></geometry>";
const LIMIT: &str = "<limit lower=\"-1\" upper=\"1\" velocity=\"2\" effort=\"1\"/>";

fn load_in(text: &str, dir: &Path, options: &UrdfOptions) -> linkavoid::Result<RobotModel> {
    RobotModel::from_urdf_str(text, dir, options)
}

/// Loads on another thread so that a load that blocks fails the test instead of hanging it.
fn load_with_timeout(text: String, dir: PathBuf, options: UrdfOptions) -> Result<(), Error> {
    let (send, receive) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = send.send(load_in(&text, &dir, &options).map(|_| ()));
    });
    receive
        .recv_timeout(Duration::from_secs(20))
        .expect("the loader did not return within 20 s")
}

/// A fresh folder under the target directory for files a test makes.
fn scratch(name: &str) -> PathBuf {
    let dir = workspace()
        .join("target/test-scratch/urdf_hostile")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn assert_short(err: &Error) {
    let line = err.to_string();
    assert!(
        line.len() < 400 && !line.contains('\n'),
        "{} characters: {}",
        line.len(),
        &line[..line.len().min(600)]
    );
}

#[test]
fn deep_xml_is_refused_before_parsing() {
    let depth = 100_000;
    let text = robot(SPHERE, LIMIT).replace(
        "<link name=\"base\"/>",
        &format!(
            "<link name=\"base\"/>{}{}",
            "<a>".repeat(depth),
            "</a>".repeat(depth)
        ),
    );
    let err = load_in(&text, &fixture(""), &UrdfOptions::default()).unwrap_err();
    assert!(
        matches!(&err, Error::UrdfRead { reason, .. }
            if reason.contains(&format!("nested deeper than {MAX_XML_DEPTH} elements"))),
        "{err:?}"
    );
    assert_short(&err);
    // Depth within the limit still parses (unknown elements are ignored).
    let shallow = robot(SPHERE, LIMIT).replace(
        "<link name=\"base\"/>",
        &format!(
            "<link name=\"base\"/>{}{}",
            "<a>".repeat(20),
            "</a>".repeat(20)
        ),
    );
    load_in(&shallow, &fixture(""), &UrdfOptions::default()).unwrap();
}

#[test]
fn negative_or_nan_limits_are_refused() {
    for (limit, field) in [
        (
            "<limit lower=\"-1\" upper=\"1\" velocity=\"-5\" effort=\"1\"/>",
            "velocity",
        ),
        (
            "<limit lower=\"-1\" upper=\"1\" velocity=\"nan\" effort=\"1\"/>",
            "velocity",
        ),
        (
            "<limit lower=\"nan\" upper=\"1\" velocity=\"1\" effort=\"1\"/>",
            "lower",
        ),
        (
            "<limit lower=\"-1\" upper=\"NaN\" velocity=\"1\" effort=\"1\"/>",
            "upper",
        ),
    ] {
        let err =
            load_in(&robot(SPHERE, limit), &fixture(""), &UrdfOptions::default()).expect_err(limit);
        assert!(
            matches!(&err, Error::UrdfInvalid { reason, .. }
                if reason.starts_with(&format!("joint 'j': limit {field} must be"))),
            "{limit}: {err:?}"
        );
    }
    // An infinite velocity is no limit, as an absent one is.
    let model = load_in(
        &robot(
            SPHERE,
            "<limit lower=\"-1\" upper=\"1\" velocity=\"inf\" effort=\"1\"/>",
        ),
        &fixture(""),
        &UrdfOptions::default(),
    )
    .unwrap();
    assert_eq!(model.joints[0].limits.velocity, f64::INFINITY);
}

#[test]
fn a_cycle_not_connected_to_the_root_is_refused() {
    let text = robot(SPHERE, LIMIT).replace(
        "</robot>",
        r#"<link name="c1"/><link name="c2"/>
  <joint name="c12" type="fixed"><parent link="c1"/><child link="c2"/></joint>
  <joint name="c21" type="fixed"><parent link="c2"/><child link="c1"/></joint>
</robot>"#,
    );
    let err = load_in(&text, &fixture(""), &UrdfOptions::default()).unwrap_err();
    assert!(
        matches!(&err, Error::UrdfInvalid { reason, .. } if reason.contains("cycle")
            && reason.contains("c1") && reason.contains("c2")),
        "{err:?}"
    );
}

#[test]
fn a_fifo_as_mesh_is_refused_without_blocking() {
    let dir = scratch("fifo");
    let fifo = dir.join("pipe.stl");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo runs");
    assert!(made.success());
    let text = robot("<geometry><mesh filename=\"pipe.stl\"/></geometry>", LIMIT);
    let err = load_with_timeout(text, dir, UrdfOptions::default()).unwrap_err();
    assert!(
        matches!(&err, Error::Mesh { reason, .. } if reason.contains("not a regular file")),
        "{err:?}"
    );
}

#[test]
fn a_fifo_as_description_is_refused_without_blocking() {
    let dir = scratch("fifo_urdf");
    let fifo = dir.join("robot.urdf");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let (send, receive) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = send.send(RobotModel::from_urdf_file(&fifo, &UrdfOptions::default()).map(|_| ()));
    });
    let err = receive
        .recv_timeout(Duration::from_secs(20))
        .expect("returns")
        .unwrap_err();
    assert!(
        matches!(&err, Error::UrdfRead { reason, .. } if reason.contains("not a regular file")),
        "{err:?}"
    );
}

/// A binary STL of `triangles` triangles with vertices on a grid, at `path`.
fn write_binary_stl(path: &Path, triangles: usize) {
    let mut bytes = vec![0u8; 80];
    bytes.extend_from_slice(&(triangles as u32).to_le_bytes());
    for t in 0..triangles {
        bytes.extend_from_slice(&[0u8; 12]);
        for v in 0..3 {
            let k = (3 * t + v) as u32;
            for c in [k % 10, k / 10 % 10, k / 100 % 10] {
                bytes.extend_from_slice(&(c as f32 * 0.01).to_le_bytes());
            }
        }
        bytes.extend_from_slice(&[0, 0]);
    }
    std::fs::write(path, bytes).unwrap();
}

/// A binary STL of `triangles` triangles whose vertices are all distinct, on a helix.
fn write_distinct_stl(path: &Path, triangles: usize) {
    let mut bytes = vec![0u8; 80];
    bytes.extend_from_slice(&(triangles as u32).to_le_bytes());
    for k in 0..3 * triangles {
        if k % 3 == 0 {
            bytes.extend_from_slice(&[0u8; 12]);
        }
        let angle = k as f64 * 0.01;
        for c in [angle.cos(), angle.sin(), k as f64 * 1e-4] {
            bytes.extend_from_slice(&(c as f32).to_le_bytes());
        }
        if k % 3 == 2 {
            bytes.extend_from_slice(&[0, 0]);
        }
    }
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn meshes_beyond_the_size_limits_are_refused_before_reading() {
    let dir = scratch("big");
    write_binary_stl(&dir.join("many.stl"), MAX_MESH_TRIANGLES + 1);
    // A file larger than the byte limit, sparse: nothing is written to disk.
    let huge = std::fs::File::create(dir.join("huge.stl")).unwrap();
    huge.set_len(MAX_MESH_BYTES + 1).unwrap();
    let many_obj: String = (0..3 * MAX_MESH_TRIANGLES + 1)
        .map(|i| format!("v {i} 0 {}\n", i % 7))
        .collect();
    std::fs::write(dir.join("many.obj"), many_obj).unwrap();
    write_distinct_stl(&dir.join("distinct.stl"), MAX_HULL_POINTS / 3 + 1);
    for (file, expected) in [
        (
            "distinct.stl",
            format!("at most {MAX_HULL_POINTS} are hulled"),
        ),
        (
            "many.stl",
            format!("at most {MAX_MESH_TRIANGLES} triangles"),
        ),
        ("huge.stl", format!("at most {MAX_MESH_BYTES} bytes")),
        (
            "many.obj",
            format!("at most {} vertices", 3 * MAX_MESH_TRIANGLES),
        ),
    ] {
        let started = Instant::now();
        let text = robot(
            &format!("<geometry><mesh filename=\"{file}\"/></geometry>"),
            LIMIT,
        );
        let err = load_in(&text, &dir, &UrdfOptions::default()).unwrap_err();
        assert!(
            matches!(&err, Error::Mesh { reason, .. } if reason.contains(&expected)),
            "{file}: {err:?}"
        );
        assert_short(&err);
        println!("{file}: refused in {:?}", started.elapsed());
    }
    // Under the limits a mesh still loads; three meshes of all but the limit of distinct points
    // each exceed the model's limit together.
    write_binary_stl(&dir.join("ok.stl"), 1000);
    let text = robot("<geometry><mesh filename=\"ok.stl\"/></geometry>", LIMIT);
    load_in(&text, &dir, &UrdfOptions::default()).unwrap();
    write_distinct_stl(&dir.join("large.stl"), MAX_HULL_POINTS / 3);
    let large = "<geometry><mesh filename=\"large.stl\"/></geometry>";
    let text = robot(
        &format!("{large}</collision><collision>{large}</collision><collision>{large}"),
        LIMIT,
    );
    let err = load_in(&text, &dir, &UrdfOptions::default()).unwrap_err();
    assert!(
        err.to_string()
            .contains(&format!("at most {MAX_MODEL_HULL_POINTS} are hulled")),
        "{err}"
    );
}

#[test]
fn too_many_links_are_refused_with_a_short_line() {
    let leaves = 20_000;
    let mut text = String::from("<robot name=\"r\"><link name=\"base\"/>");
    for i in 0..leaves {
        text.push_str(&format!(
            "<link name=\"leaf_{i}\"/><joint name=\"j{i}\" type=\"continuous\"><parent \
             link=\"base\"/><child link=\"leaf_{i}\"/></joint>"
        ));
    }
    text.push_str("</robot>");
    let started = Instant::now();
    let err = load_in(&text, &fixture(""), &UrdfOptions::default()).unwrap_err();
    println!("{leaves} leaves refused in {:?}", started.elapsed());
    assert!(
        matches!(&err, Error::UrdfInvalid { reason, .. }
            if reason.contains(&format!("at most {MAX_LINKS} links"))),
        "{err:?}"
    );
    assert_short(&err);
    // Under the limit, the error about several leaves lists a few and counts the rest.
    let mut text = String::from("<robot name=\"r\"><link name=\"base\"/>");
    for i in 0..500 {
        text.push_str(&format!(
            "<link name=\"leaf_{i}\"/><joint name=\"j{i}\" type=\"continuous\"><parent \
             link=\"base\"/><child link=\"leaf_{i}\"/></joint>"
        ));
    }
    text.push_str("</robot>");
    let err = load_in(&text, &fixture(""), &UrdfOptions::default()).unwrap_err();
    assert!(
        err.to_string().contains("has 500 leaves") && err.to_string().contains("490 more"),
        "{err}"
    );
    assert_short(&err);
}

#[test]
fn meshes_outside_the_mesh_root_are_not_read() {
    // The description's folder is the default root: a path out of it is refused, whether
    // relative (`../`) or absolute, before anything is opened.
    let inside = fixture("meshes");
    let outside = fixture("packages/fixture_parts/meshes/octahedron.obj");
    let octahedron = "../packages/fixture_parts/meshes/octahedron.obj";
    for (filename, options) in [
        (octahedron.to_string(), UrdfOptions::default()),
        (format!("./{octahedron}"), UrdfOptions::default()),
        (outside.display().to_string(), UrdfOptions::default()),
        (
            format!("file://{}", outside.display()),
            UrdfOptions::default(),
        ),
        ("/dev/zero".to_string(), UrdfOptions::default()),
        ("/etc/passwd".to_string(), UrdfOptions::default()),
        (
            "package://fixture_parts/../../chain.urdf".to_string(),
            fixture_options(None),
        ),
    ] {
        let text = robot(
            &format!("<geometry><mesh filename=\"{filename}\"/></geometry>"),
            LIMIT,
        );
        let err = load_with_timeout(text, inside.clone(), options).expect_err(&filename);
        assert!(
            matches!(&err, Error::Mesh { reason, .. } if reason.contains("outside the mesh roots")),
            "{filename}: {err:?}"
        );
        assert_short(&err);
    }
    // Inside the folder, and with the root widened, the same files load.
    let text = robot(
        "<geometry><mesh filename=\"cube_binary.stl\"/></geometry>",
        LIMIT,
    );
    load_in(&text, &inside, &UrdfOptions::default()).unwrap();
    let widened = UrdfOptions {
        mesh_root: Some(fixture("")),
        ..fixture_options(None)
    };
    for filename in [
        "../meshes/cube_binary.stl".to_string(),
        octahedron.to_string(),
        outside.display().to_string(),
        fixture("meshes/cube_binary.stl").display().to_string(),
    ] {
        let text = robot(
            &format!("<geometry><mesh filename=\"{filename}\"/></geometry>"),
            LIMIT,
        );
        load_in(&text, &inside, &widened).unwrap_or_else(|e| panic!("{filename}: {e}"));
    }
    // The package paths are roots too (the fixture chain reads one).
    RobotModel::from_urdf_file(fixture("chain.urdf"), &fixture_options(Some("tool"))).unwrap();
}

/// Flips, inserts, deletes and duplicates bytes of real descriptions and loads the result:
/// whatever the bytes, the loader returns (a model or an error) without panicking. Bounded to
/// about 3 s; prints how many cases ran.
#[test]
fn mutated_descriptions_never_panic() {
    let sources = [
        std::fs::read(fixture("chain.urdf")).unwrap(),
        std::fs::read(workspace().join("urdf/iiwa14.urdf")).unwrap(),
    ];
    let interesting: &[&[u8]] = &[
        b"<",
        b">",
        b"/>",
        b"\"",
        b"nan",
        b"-1e308",
        b"inf",
        b"0",
        b"-",
        b"</link>",
        b"<joint",
        b"type=\"revolute\"",
        b"package://",
        b"../",
        b"&amp;",
        b"<!--",
        b"\xff",
    ];
    let mut rng = Rng::new(12);
    let options = fixture_options(None);
    let started = Instant::now();
    let (mut cases, mut loaded, mut panics) = (0usize, 0usize, Vec::new());
    while started.elapsed() < Duration::from_secs(3) && cases < 20_000 {
        let mut bytes = sources[cases % sources.len()].clone();
        for _ in 0..1 + rng.next_u64() % 4 {
            let at = (rng.next_u64() as usize) % bytes.len().max(1);
            match rng.next_u64() % 5 {
                0 => bytes[at] = rng.next_u64() as u8,
                1 => {
                    bytes.remove(at);
                }
                2 => {
                    let piece = interesting[(rng.next_u64() as usize) % interesting.len()];
                    bytes.splice(at..at, piece.iter().copied());
                }
                3 => {
                    let end = (at + 1 + (rng.next_u64() as usize) % 64).min(bytes.len());
                    let copy = bytes[at..end].to_vec();
                    bytes.splice(at..at, copy);
                }
                _ => {
                    let end = (at + 1 + (rng.next_u64() as usize) % 64).min(bytes.len());
                    bytes.drain(at..end);
                }
            }
        }
        let text = String::from_utf8_lossy(&bytes).into_owned();
        let result =
            std::panic::catch_unwind(|| RobotModel::from_urdf_str(&text, &fixture(""), &options));
        match result {
            Ok(Ok(_)) => loaded += 1,
            Ok(Err(_)) => {}
            Err(_) => panics.push(cases),
        }
        cases += 1;
    }
    println!(
        "{cases} mutated descriptions in {:?}: {loaded} loaded, {} refused, {} panicked",
        started.elapsed(),
        cases - loaded - panics.len(),
        panics.len()
    );
    assert!(cases >= 200, "only {cases} cases ran");
    assert!(panics.is_empty(), "panicked on cases {panics:?}");
}
