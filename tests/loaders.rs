//! Dataset loaders on fixture files the tests write themselves (including corrupt ones), and on
//! the real TUM-VI recordings in `../shared/datasets/` in both layouts.

use ctin_exp::data::synthetic;
use ctin_exp::data::{Sequence, asl, ronin, source};
use ctin_exp::spec::{DatasetFormat, Grid};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const T0_NS: i64 = 1_500_000_000_000_000_000;

/// A 50 s synthetic walk, the ground truth of which has a 1 s occlusion at 25 s.
fn walk() -> Sequence {
    let text =
        "name: d\nbase:\n  dataset: { subjects: 1, seen_subjects: 1, sequences_per_subject: 3 }\n";
    let spec = Grid::parse(Path::new("d.yaml"), text.into())
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset;
    let subject = synthetic::subjects(&spec).remove(0);
    synthetic::walk(&subject, "w", 50.0, 200.0, 1)
}

fn ns(t: f64) -> i64 {
    T0_NS + (t * 1e9).round() as i64
}

/// Writes `walk` in the ASL layout under `root/name`, ground truth at 100 Hz with a gap.
fn write_asl(
    root: &Path,
    name: &str,
    walk: &Sequence,
    edit: impl Fn(&mut String, &mut String),
) -> PathBuf {
    let folder = root.join(name);
    std::fs::create_dir_all(folder.join("mav0/imu0")).unwrap();
    std::fs::create_dir_all(folder.join("mav0/mocap0")).unwrap();
    let mut imu = String::from(
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n",
    );
    for i in 0..walk.len() {
        let (g, a) = (walk.gyro[i], walk.acc[i]);
        writeln!(
            imu,
            "{},{},{},{},{},{},{}",
            ns(walk.times[i]),
            g.x,
            g.y,
            g.z,
            a.x,
            a.y,
            a.z
        )
        .unwrap();
    }
    let mut mocap = String::from(
        "#timestamp [ns], p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n",
    );
    for i in (0..walk.len()).step_by(2) {
        let t = walk.times[i];
        if (25.0..26.0).contains(&t) {
            continue; // an occlusion
        }
        let (p, q) = (walk.position[i], walk.orientation_truth[i]);
        writeln!(
            mocap,
            "{}, {}, {}, {}, {}, {}, {}, {}",
            ns(t),
            p.x,
            p.y,
            p.z,
            q.w,
            q.i,
            q.j,
            q.k
        )
        .unwrap();
    }
    edit(&mut imu, &mut mocap);
    std::fs::write(folder.join("mav0/imu0/data.csv"), imu).unwrap();
    std::fs::write(folder.join("mav0/mocap0/data.csv"), mocap).unwrap();
    folder
}

const RULES: asl::SegmentRules = asl::SegmentRules {
    max_gap_s: 0.25,
    min_segment_s: 20.0,
};

#[test]
fn asl_recording_splits_at_the_occlusion_and_matches_the_walk() {
    let dir = tempfile::tempdir().unwrap();
    let w = walk();
    let folder = write_asl(dir.path(), "dataset-room9_512_16", &w, |_, _| {});
    let sequences = asl::load(&folder, "dataset-room9_512_16", "room9", RULES).unwrap();
    assert_eq!(sequences.len(), 2, "one occlusion, two segments");
    assert_eq!(sequences[0].name, "dataset-room9_512_16_seg0");
    let first = &sequences[0];
    assert!(
        (first.rate_hz() - 200.0).abs() < 0.01,
        "rate from timestamps: {}",
        first.rate_hz()
    );
    assert!(first.times[first.len() - 1] < 25.0 && sequences[1].times[0] > 26.0 - 0.02);
    // Ground truth at 100 Hz interpolated back to 200 Hz: within millimetres of the truth.
    let worst = first
        .position
        .iter()
        .zip(&w.position)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(worst < 5e-3, "interpolated position off by {worst} m");
    assert!(
        first.orientation_device.is_none(),
        "the ASL layout has no device orientation"
    );
    assert_eq!(first.acc[10], w.acc[10]);
}

fn asl_error(edit: impl Fn(&mut String, &mut String)) -> String {
    let dir = tempfile::tempdir().unwrap();
    let folder = write_asl(dir.path(), "dataset-room9", &walk(), edit);
    asl::load(&folder, "dataset-room9", "room9", RULES)
        .unwrap_err()
        .to_string()
}

/// Replaces line `n` (0-based, header included) of `text` with `f(line)`.
fn edit_line(text: &mut String, n: usize, f: impl Fn(&str) -> String) {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[n] = f(&lines[n]);
    *text = lines.join("\n") + "\n";
}

/// Rewrites every data row of `text` (the header line is kept) with `f`.
fn edit_rows(text: &mut String, f: impl Fn(&str) -> String) {
    let mut lines = text.lines();
    let mut out = lines.next().unwrap_or_default().to_string() + "\n";
    for line in lines {
        out.push_str(&f(line));
        out.push('\n');
    }
    *text = out;
}

#[test]
fn asl_refuses_broken_files_naming_file_field_and_line() {
    let swap = |imu: &mut String, _: &mut String| {
        let lines: Vec<&str> = imu.lines().collect();
        let (a, b) = (lines[100].to_string(), lines[101].to_string());
        edit_line(imu, 100, |_| b.clone());
        edit_line(imu, 101, |_| a.clone());
    };
    let e = asl_error(swap);
    assert!(
        e.contains("imu0/data.csv: timestamp: row 101: decreasing timestamp"),
        "{e}"
    );

    let e = asl_error(|imu, _| {
        edit_line(imu, 50, |l| {
            l.split(',').take(4).collect::<Vec<_>>().join(",") + ",NaN,1,2"
        })
    });
    assert!(
        e.contains("imu0/data.csv: acc: row 50: value is NaN"),
        "{e}"
    );

    let e = asl_error(|imu, _| {
        edit_line(imu, 7, |l| {
            l.split(',').take(3).collect::<Vec<_>>().join(",")
        })
    });
    assert!(
        e.contains("imu0/data.csv") && e.contains("line 8") && e.contains("expected 7"),
        "{e}"
    );

    let e = asl_error(|imu, _| edit_line(imu, 9, |l| l.replacen(',', ",abc", 1)));
    assert!(e.contains("line 10") && e.contains("not a number"), "{e}");

    // Acceleration in g instead of m/s².
    let in_g = |imu: &mut String, _: &mut String| {
        edit_rows(imu, |line| {
            let mut fields: Vec<String> = line.split(',').map(str::to_string).collect();
            for f in &mut fields[4..7] {
                *f = (f.parse::<f64>().unwrap() / 9.81).to_string();
            }
            fields.join(",")
        })
    };
    let e = asl_error(in_g);
    assert!(e.contains("looks like it is in g"), "{e}");

    // Quaternions written x, y, z, w.
    let xyzw = |_: &mut String, mocap: &mut String| {
        edit_rows(mocap, |line| {
            let f: Vec<&str> = line.split(", ").collect();
            [f[0], f[1], f[2], f[3], f[5], f[6], f[7], f[4]].join(", ")
        })
    };
    let e = asl_error(xyzw);
    assert!(
        e.contains("mocap0/data.csv: quaternion: rotating the accelerometer"),
        "{e}"
    );
    assert!(e.contains("w, x, y, z order"), "{e}");

    let e = asl_error(|_, mocap| edit_line(mocap, 5, |l| l.replacen(", 0.", ", 3.", 5)));
    assert!(
        e.contains("mocap0/data.csv: quaternion: row 5: quaternion norm"),
        "{e}"
    );

    let e = asl_error(|imu, _| *imu = imu.lines().next().unwrap().to_string() + "\n");
    assert!(e.contains("no data rows"), "{e}");
}

/// Writes `walk` in the RoNIN layout under `root/name` (optionally cut in half), with `info`.
fn write_ronin(root: &Path, name: &str, walk: &Sequence, truncate: bool, info: &str) -> PathBuf {
    let folder = root.join(name);
    let mut shifted = walk.clone();
    shifted.times = walk.times.iter().map(|t| 1.5e9 + t).collect(); // epochs, as real files have
    ronin::write(&folder, &shifted).unwrap();
    if truncate {
        let bytes = std::fs::read(folder.join("data.hdf5")).unwrap();
        std::fs::write(folder.join("data.hdf5"), &bytes[..bytes.len() / 2]).unwrap();
    }
    std::fs::write(folder.join("info.json"), info).unwrap();
    folder
}

const INFO: &str = r#"{"imu_init_gyro_bias": [0, 0, 0], "imu_acce_bias": [0, 0, 0], "imu_acce_scale": [1, 1, 1], "start_frame": 0, "device": "synthetic"}"#;

#[test]
fn ronin_sequence_round_trips_and_applies_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let w = walk();
    let folder = write_ronin(dir.path(), "a001_1", &w, false, INFO);
    let s = ronin::load(&folder, "a001_1", "a001").unwrap();
    assert_eq!(s.len(), w.len());
    assert_eq!(s.position, w.position);
    assert_eq!(s.acc, w.acc);
    assert!((s.rate_hz() - 200.0).abs() < 1e-6);
    // The device orientation is aligned to the truth at the first sample.
    let device = s.orientation_device.as_ref().unwrap();
    assert!(device[0].angle_to(&s.orientation_truth[0]) < 1e-9);

    let calibrated = r#"{"imu_init_gyro_bias": [0.1, 0, 0], "imu_acce_bias": [0, 0, 0.5], "imu_acce_scale": [1, 1, 2], "start_frame": 10}"#;
    let folder = write_ronin(dir.path(), "a001_2", &w, false, calibrated);
    let c = ronin::load(&folder, "a001_2", "a001").unwrap();
    assert_eq!(c.len(), w.len() - 10, "start_frame drops samples");
    assert!((c.gyro[0].x - (w.gyro[10].x - 0.1)).abs() < 1e-12);
    assert!((c.acc[0].z - 2.0 * (w.acc[10].z - 0.5)).abs() < 1e-12);
    assert_eq!(c.times[0], 0.0);
}

#[test]
fn ronin_refuses_broken_files() {
    let dir = tempfile::tempdir().unwrap();
    let w = walk();
    let truncated = write_ronin(dir.path(), "a002_1", &w, true, INFO);
    let e = ronin::load(&truncated, "a002_1", "a002")
        .unwrap_err()
        .to_string();
    assert!(e.contains("a002_1/data.hdf5"), "{e}");

    let folder = write_ronin(
        dir.path(),
        "a002_2",
        &w,
        false,
        r#"{"imu_acce_bias": [0, 0, 0]}"#,
    );
    let e = ronin::load(&folder, "a002_2", "a002")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("info.json") && e.contains("imu_init_gyro_bias"),
        "{e}"
    );

    let garbage = dir.path().join("a002_3");
    std::fs::create_dir_all(&garbage).unwrap();
    std::fs::write(garbage.join("data.hdf5"), b"not an hdf5 file at all").unwrap();
    std::fs::write(garbage.join("info.json"), INFO).unwrap();
    let e = ronin::load(&garbage, "a002_3", "a002")
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a readable HDF5 file"), "{e}");
}

fn shared_datasets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/datasets")
}

#[test]
fn tumvi_loads_in_both_layouts_with_the_same_trajectories() {
    let root = shared_datasets();
    assert!(
        root.is_dir(),
        "the TUM-VI recordings are expected at {} (CI has them)",
        root.display()
    );
    let grid = |format: &str, folder: &str, pattern: &str| {
        let text = format!(
            "name: t\nbase:\n  dataset: {{ format: {format}, root: {:?}, subject_pattern: {pattern:?} }}\n  preprocess: {{ orientation_test: ground_truth }}\n",
            root.join(folder).display().to_string()
        );
        Grid::parse(Path::new("t.yaml"), text)
            .unwrap()
            .resolve(&[], 0)
            .unwrap()
            .dataset
    };
    let ronin = source::load(&grid("ronin", "tumvi-room-ronin", "^tumvi_(room[0-9]+)_")).unwrap();
    let asl = source::load(&grid("asl", "tumvi-room-asl", "^dataset-(room[0-9]+)_")).unwrap();
    assert_eq!(
        ronin.seen_subjects,
        vec!["room1", "room2", "room3", "room4"]
    );
    assert_eq!(asl.seen_subjects, ronin.seen_subjects);
    assert_eq!(
        asl.sequences.len(),
        ronin.sequences.len(),
        "the same occlusion gaps split the rooms"
    );
    for (a, r) in asl.sequences.iter().zip(&ronin.sequences) {
        assert_eq!(a.subject, r.subject);
        assert!(
            (a.rate_hz() - 199.4).abs() < 1.0,
            "{}: {} Hz",
            a.name,
            a.rate_hz()
        );
        assert!(
            (a.duration_s() - r.duration_s()).abs() < 0.05,
            "{} vs {}",
            a.name,
            r.name
        );
        let n = a.len().min(r.len());
        let worst = (0..n)
            .map(|i| (a.position[i] - r.position[i]).norm())
            .fold(0.0, f64::max);
        assert!(
            worst < 0.01,
            "{} vs {}: positions differ by {worst} m",
            a.name,
            r.name
        );
    }
    assert_eq!(DatasetFormat::Asl.name(), "asl");
}

/// Writes `walk` in the RIDI layout under `root/name/processed/data.csv`, with a pandas index
/// column, the columns RIDI has, and `edit` applied to the text.
/// Writes `walk` as a RIDI sequence folder `root/name`, its CSV text passed through `edit`.
fn write_ridi(root: &Path, name: &str, walk: &Sequence, edit: impl Fn(&mut String)) -> PathBuf {
    let folder = root.join(name);
    ctin_exp::data::ridi::write(&folder, walk).unwrap();
    let file = ctin_exp::data::ridi::data_file(&folder);
    let mut text = std::fs::read_to_string(&file).unwrap();
    edit(&mut text);
    std::fs::write(&file, text).unwrap();
    folder
}

#[test]
fn ridi_sequence_loads_by_column_name_and_refuses_broken_files() {
    use ctin_exp::data::ridi;
    let dir = tempfile::tempdir().unwrap();
    let w = walk();
    let folder = write_ridi(dir.path(), "dan_bag1", &w, |_| {});
    let s = ridi::load(&folder, "dan_bag1", "dan").unwrap();
    assert_eq!((s.len(), s.attachment.as_str()), (w.len(), "bag"));
    assert!((s.rate_hz() - 200.0).abs() < 0.01);
    let worst = s
        .position
        .iter()
        .zip(&w.position)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9);
    assert!(s.orientation_device.as_ref().unwrap()[0].angle_to(&s.orientation_truth[0]) < 1e-9);

    let folder = write_ridi(dir.path(), "dan_bag2", &w, |t| {
        *t = t.replacen(",rv_z", ",rv_q", 1)
    });
    let e = ridi::load(&folder, "dan_bag2", "dan")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dan_bag2/processed/data.csv: rv_z: missing column"),
        "{e}"
    );
    let folder = write_ridi(dir.path(), "dan_bag3", &w, |t| {
        edit_line(t, 9, |l| l.replacen(",0,0,0,", ",0,0,0,x", 1))
    });
    let e = ridi::load(&folder, "dan_bag3", "dan")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("pos_x: line 10:") && e.contains("not a number"),
        "{e}"
    );

    // A grid can train on it: the root lists RIDI folders, subjects from the names.
    let spec_text = format!(
        "name: r\nbase:\n  dataset: {{ format: ridi, root: {:?} }}\n",
        dir.path().display().to_string()
    );
    std::fs::remove_dir_all(dir.path().join("dan_bag2")).unwrap();
    std::fs::remove_dir_all(dir.path().join("dan_bag3")).unwrap();
    let spec = Grid::parse(Path::new("r.yaml"), spec_text)
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset;
    let loaded = source::load(&spec).unwrap();
    assert_eq!(loaded.seen_subjects, vec!["dan"]);
}

/// The dataset settings of a grid reading `format` from `root`, with `extra` dataset keys.
fn file_dataset_spec(format: &str, root: &Path, extra: &str) -> ctin_exp::spec::DatasetSpec {
    let text = format!(
        "name: d\nbase:\n  dataset: {{ format: {format}, root: {:?}{extra} }}\n  preprocess: {{ orientation_test: device }}\n",
        root.display().to_string()
    );
    Grid::parse(Path::new("d.yaml"), text)
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset
}

/// The TUM-VI-free fixtures of OxIOD: `root/<group>/<dataN>/syn/imu1.csv + vi1.csv`.
fn oxiod_spec(root: &Path) -> ctin_exp::spec::DatasetSpec {
    file_dataset_spec("oxiod", root, ", min_segment_s: 1.0")
}

fn worst_position_error(a: &Sequence, b: &Sequence) -> f64 {
    a.position
        .iter()
        .zip(&b.position)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max)
}

#[test]
fn oxiod_recordings_round_trip_through_core_motion_conventions() {
    use ctin_exp::data::oxiod;
    let dir = tempfile::tempdir().unwrap();
    let w = walk();
    oxiod::write(&dir.path().join("handheld/data1"), &w).unwrap();
    oxiod::write(&dir.path().join("multi users/user2"), &w).unwrap();
    let loaded = source::load(&oxiod_spec(dir.path())).unwrap();
    let names: Vec<(&str, &str, &str)> = loaded
        .sequences
        .iter()
        .map(|s| (s.name.as_str(), s.subject.as_str(), s.attachment.as_str()))
        .collect();
    assert_eq!(
        names,
        [
            ("handheld-data1_imu1", "handheld", "handheld"),
            ("multi users-user2_imu1", "user2", "multi users")
        ]
    );
    let s = &loaded.sequences[0];
    assert_eq!(s.len(), w.len());
    assert!(worst_position_error(s, &w) < 1e-6);
    let worst_acc = s
        .acc
        .iter()
        .zip(&w.acc)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(worst_acc < 1e-5, "specific force differs by {worst_acc}");
    let device = s.orientation_device.as_ref().unwrap();
    let worst_device = device
        .iter()
        .zip(w.orientation_device.as_ref().unwrap())
        .map(|(a, b)| a.angle_to(b))
        .fold(0.0, f64::max);
    assert!(
        worst_device < 1e-6,
        "attitude differs by {worst_device} rad"
    );
}

#[test]
fn oxiod_refuses_broken_files_naming_file_field_and_line() {
    use ctin_exp::data::oxiod;
    let w = walk();
    let error = |edit: &dyn Fn(&Path)| {
        let dir = tempfile::tempdir().unwrap();
        let folder = dir.path().join("pocket/data1");
        oxiod::write(&folder, &w).unwrap();
        edit(&folder.join("syn"));
        oxiod::load(&folder.join("syn/imu1.csv"), "p", "pocket", "pocket")
            .unwrap_err()
            .to_string()
    };
    let rewrite = |file: &Path, f: &dyn Fn(usize, &str) -> String| {
        let text = std::fs::read_to_string(file).unwrap();
        let lines: Vec<String> = text.lines().enumerate().map(|(i, l)| f(i, l)).collect();
        std::fs::write(file, lines.join("\n") + "\n").unwrap();
    };
    // Accelerations already in m/s² (×9.8 once more when read as g).
    let e = error(&|syn| {
        rewrite(&syn.join("imu1.csv"), &|_, l| {
            let mut v: Vec<String> = l.split(',').map(str::to_string).collect();
            for value in &mut v[7..13] {
                *value = format!("{}", value.parse::<f64>().unwrap() * 9.80665);
            }
            v.join(",")
        })
    });
    assert!(e.contains("imu1.csv: acc: mean |a|"), "{e}");
    // Quaternions written w, x, y, z instead of x, y, z, w.
    let e = error(&|syn| {
        rewrite(&syn.join("vi1.csv"), &|_, l| {
            let v: Vec<&str> = l.split(',').collect();
            [&v[..5], &[v[8], v[5], v[6], v[7]]].concat().join(",")
        })
    });
    assert!(
        e.contains("vi1.csv: rotation:") && e.contains("x, y, z, w"),
        "{e}"
    );
    // A row fewer in the Vicon file than in the IMU file.
    let e = error(&|syn| {
        let text = std::fs::read_to_string(syn.join("vi1.csv")).unwrap();
        let kept: Vec<&str> = text.lines().skip(1).collect();
        std::fs::write(syn.join("vi1.csv"), kept.join("\n") + "\n").unwrap();
    });
    assert!(
        e.contains("vi1.csv: rows:") && e.contains("synchronised"),
        "{e}"
    );
    // A damaged number and a truncated last line.
    let e = error(&|syn| {
        rewrite(&syn.join("imu1.csv"), &|i, l| {
            if i == 41 {
                l.replacen(',', ",x", 1)
            } else {
                l.to_string()
            }
        })
    });
    assert!(
        e.contains("line 42, column 2") && e.contains("not a number"),
        "{e}"
    );
    let e = error(&|syn| {
        let text = std::fs::read_to_string(syn.join("imu1.csv")).unwrap();
        std::fs::write(syn.join("imu1.csv"), &text[..text.len() - 40]).unwrap();
    });
    assert!(e.contains("columns; expected 16"), "{e}");
}

/// A 50 s walk of a perfect sensor (levelling IDOL's world frame is then exact to the walk's
/// mean acceleration).
fn ideal_walk() -> Sequence {
    let text = "name: d\nbase:\n  dataset: { subjects: 1, seen_subjects: 1 }\n";
    let spec = Grid::parse(Path::new("d.yaml"), text.into())
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset;
    let mut subject = synthetic::subjects(&spec).remove(0);
    subject.sensor = synthetic::SensorModel::ideal();
    synthetic::walk(&subject, "w", 50.0, 100.0, 1)
}

#[test]
fn idol_feather_files_load_with_the_world_frame_levelled() {
    use ctin_exp::data::idol;
    use nalgebra::{UnitQuaternion, Vector3};
    let dir = tempfile::tempdir().unwrap();
    let w = ideal_walk();
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.2);
    idol::write(&dir.path().join("building1/known/walk3.feather"), &w, tilt).unwrap();
    let text = format!(
        "name: i\nbase:\n  dataset: {{ format: idol, root: {:?} }}\n",
        dir.path().display().to_string()
    );
    let spec = Grid::parse(Path::new("i.yaml"), text)
        .unwrap()
        .resolve(&[], 0)
        .unwrap()
        .dataset;
    let loaded = source::load(&spec).unwrap();
    let s = &loaded.sequences[0];
    assert_eq!(
        (s.name.as_str(), s.subject.as_str()),
        ("building1-known-walk3", "building1")
    );
    assert!((s.rate_hz() - 100.0).abs() < 1e-6);
    let worst = worst_position_error(s, &w);
    assert!(worst < 0.1, "levelled positions depart by {worst} m");
    let angle = s.orientation_truth[0].angle_to(&w.orientation_truth[0]);
    assert!(angle < 0.005, "levelled orientation off by {angle} rad");
}

#[test]
fn idol_refuses_files_arrow_cannot_read_or_that_lack_columns() {
    use ctin_exp::data::idol;
    use nalgebra::UnitQuaternion;
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("walk.feather");
    idol::write(&file, &ideal_walk(), UnitQuaternion::identity()).unwrap();
    assert!(idol::load(&file, "walk", "b").is_ok());
    let bytes = std::fs::read(&file).unwrap();

    let refusal = |file: &Path| match idol::load(file, "walk", "b") {
        Ok(s) => panic!("a broken file loaded ({} samples)", s.len()),
        Err(e) => e.to_string(),
    };
    // Rewritten in place: the reader must not see the file as it was before.
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    let e = refusal(&file);
    assert!(e.contains("walk.feather: feather:"), "{e}");
    std::fs::write(&file, b"not arrow at all").unwrap();
    let e = refusal(&file);
    assert!(e.contains("walk.feather: feather:"), "{e}");

    // A file whose column is renamed.
    let renamed = String::from_utf8_lossy(&bytes).contains("processedPosZ");
    assert!(renamed, "column names are stored as text in the schema");
    // The schema is stored twice (after the magic and in the footer): rename it in both.
    let patched: Vec<u8> = {
        let needle = b"processedPosZ";
        let mut out = bytes.clone();
        while let Some(at) = out.windows(needle.len()).position(|w| w == needle) {
            out[at + needle.len() - 1] = b'Q';
        }
        out
    };
    std::fs::write(&file, patched).unwrap();
    let e = refusal(&file);
    assert!(e.contains("processedPosZ: missing column"), "{e}");
}

/// A Feather file on which polars' reader panics (an input the fuzzer found) is refused as
/// corrupt, and the decoder's panic is not printed before the refusal: the user sees one error.
#[test]
fn a_feather_file_that_panics_the_decoder_is_refused_without_its_panic() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz/regressions/idol_feather/polars-ipc-read-assertion.feather");
    let out = crate::common::ctin_exp(
        Path::new(env!("CARGO_MANIFEST_DIR")),
        &["data", "inspect", file.to_str().unwrap()],
    );
    let (told, printed) = (crate::common::stderr(&out), crate::common::stdout(&out));
    assert_eq!(out.status.code(), Some(2), "{told}");
    assert!(
        printed.contains("corrupt Feather/Arrow IPC file (the decoder failed)"),
        "{printed}"
    );
    assert!(
        !told.contains("panicked") && !told.contains("stack backtrace"),
        "{told}"
    );
}

/// RIDI's lists (`name,placement` lines in the root's `*.txt`) give a sequence's placement where
/// its name does not spell it (`huayi_lopata1` was carried on the body); without them the name
/// gives it.
#[test]
fn ridi_placements_come_from_its_lists_where_present() {
    let dir = tempfile::tempdir().unwrap();
    let w = walk();
    for name in ["huayi_lopata1", "dan_bag1"] {
        write_ridi(dir.path(), name, &w, |_| {});
    }
    let attachments = || -> Vec<(String, String)> {
        source::load(&file_dataset_spec("ridi", dir.path(), ""))
            .unwrap()
            .sequences
            .iter()
            .map(|s| (s.name.clone(), s.attachment.clone()))
            .collect()
    };
    let named = |a: &str, b: &str| {
        vec![
            ("dan_bag1".to_string(), a.to_string()),
            ("huayi_lopata1".to_string(), b.to_string()),
        ]
    };
    assert_eq!(attachments(), named("bag", "lopata"));
    std::fs::write(
        dir.path().join("list_train_publish_v2.txt"),
        "huayi_lopata1,body\ndan_bag1,bag\n",
    )
    .unwrap();
    assert_eq!(attachments(), named("bag", "body"));
}

#[test]
fn every_file_format_of_the_enum_has_exactly_one_layout_and_synthetic_none() {
    use ctin_exp::data::formats::{FILE_FORMATS, Source, source};
    use ctin_exp::spec::DatasetFormat;
    let variants = crate::common::serde_variants::<DatasetFormat>();
    assert_eq!(variants.len(), 6, "{variants:?}");
    for spelled in variants {
        let format: DatasetFormat = serde_json::from_value(spelled.into()).unwrap();
        let layouts = FILE_FORMATS.iter().filter(|f| f.format() == format).count();
        match source(format) {
            Source::Synthetic => assert_eq!((format, layouts), (DatasetFormat::Synthetic, 0)),
            Source::Files(layout) => {
                assert_eq!((layout.format(), layouts), (format, 1));
                assert!(regex::Regex::new(layout.facts().default_subject_pattern).is_ok());
            }
        }
    }
}
