//! Replay regression on the committed lockstep recording (tests/data/replay/): every core
//! replays it with no difference, a changed gain shows up with the tick it starts at, bad
//! input exits 2, an older message version is named instead of a panic.
//!
//! When a core's behaviour changes on purpose, record the run again (see
//! tests/data/replay/README.md).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use polyknee_recording::read_recording;
use polyknee_supervisor::regress::{ReplayError, Service, replay_dir};

/// The committed recording: `polyknee run --lockstep` of the sim profile, a few seconds.
fn recording() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/replay/lockstep-sim")
}

fn polyknee(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_polyknee"))
        .args(args)
        .output()
        .expect("polyknee runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn every_core_replays_the_committed_recording_with_no_difference() {
    for service in Service::ALL {
        let r = replay_dir(service, &recording(), &[]).unwrap_or_else(|e| panic!("{service}: {e}"));
        let first = r
            .first
            .first()
            .map(|d| format!("{d:?}"))
            .unwrap_or_default();
        assert_eq!(
            r.differing, 0,
            "{service}: {} of {} ticks differ, the first at tick {:?}: {first}\n\
             (a core's behaviour changed: if on purpose, record tests/data/replay again)",
            r.differing, r.ticks, r.first_differing_tick
        );
        assert!(r.ticks >= 801, "{service}: only {} ticks compared", r.ticks);
    }
}

/// The same run on fused feedback (`controller.feedback = "fused"`, issue 23).
fn fused_recording() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/replay/lockstep-fused")
}

#[test]
fn every_core_replays_the_fused_recording_and_the_encoder_alone_differs() {
    for service in Service::ALL {
        let r = replay_dir(service, &fused_recording(), &[])
            .unwrap_or_else(|e| panic!("{service}: {e}"));
        assert_eq!(
            r.differing, 0,
            "{service} on fused feedback: {} of {} ticks differ, the first at tick {:?}",
            r.differing, r.ticks, r.first_differing_tick
        );
        assert!(r.ticks >= 801, "{service}: only {} ticks compared", r.ticks);
    }
    // the recorded motor positions drive the estimator: without it the controller differs
    let set = ["controller.feedback=encoder".to_string()];
    let r = replay_dir(Service::Controller, &fused_recording(), &set).expect("replays");
    assert!(
        r.differing > 0,
        "the encoder alone replayed the fused run: {r:?}"
    );
}

#[test]
fn a_changed_gain_differs_from_the_tick_it_acts_on_and_only_in_the_controller() {
    let set = ["controller.smc.lambda_per_s=31".to_string()];
    let r = replay_dir(Service::Controller, &recording(), &set).expect("replays");
    assert!(r.differing > 0, "λ = 31 /s changed nothing: {r:?}");
    let tick = r.first_differing_tick.expect("a first differing tick");
    let d = r.first.first().expect("what differed");
    assert_eq!(d.tick, tick);
    assert!(
        d.fields.iter().any(|f| f.recorded != f.replayed),
        "the report carries both values: {d:?}"
    );
    // the gain is the controller's: the planner's outputs stay the same
    let p = replay_dir(Service::Planner, &recording(), &set).expect("replays");
    assert_eq!(p.differing, 0);

    let dir = recording();
    let dir = dir.to_str().expect("utf-8 path");
    let (code, out, err) = polyknee(&["replay", "controller", dir, "--set", &set[0], "--json"]);
    assert_eq!(code, 1, "{out}{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("JSON");
    assert_eq!(v["service"], "controller");
    assert_eq!(v["differing"].as_u64(), Some(r.differing));
    assert_eq!(v["first_differing_tick"].as_u64(), Some(tick));
    let (code, out, err) = polyknee(&["replay", "controller", dir, "--set", &set[0]]);
    assert_eq!(code, 1, "{out}{err}");
    assert!(
        out.contains(&format!("first differing   tick {tick}")) && out.contains("recorded"),
        "{out}"
    );
    let (code, out, err) = polyknee(&["replay", "motor", dir, "--json"]);
    assert_eq!(code, 0, "{out}{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).expect("JSON");
    assert_eq!(
        (v["differing"].as_u64(), v["first_differing_tick"].is_null()),
        (Some(0), true)
    );
}

#[test]
fn each_core_names_the_first_tick_a_change_of_its_own_acts_on() {
    let first = |service, set: &str| {
        let r = replay_dir(service, &recording(), &[set.to_string()]).expect("replays");
        assert!(r.differing > 0, "{service} with {set}: no difference");
        let tick = r.first_differing_tick.expect("a first tick");
        (tick, r.first)
    };
    // the step starts at 0.05 s (tick 25): a slower rise differs from the tick after
    let (tick, _) = first(Service::Planner, "planner.step_rise_s=0.7");
    assert_eq!(tick, 26);
    // the encoder freezes at 0.45 s (tick 225): a larger travel before the frozen-encoder
    // hold cannot change anything earlier
    let (tick, d) = first(Service::Controller, "safety.frozen_travel_mm=4");
    assert!(
        tick > 225,
        "frozen-encoder hold changed at tick {tick}: {d:?}"
    );
    // a lower command limit: the guard rejects the first command above it
    let (tick, d) = first(Service::Motor, "safety.max_command_rpm=4000");
    assert!(
        tick > 0 && d[0].fields.iter().any(|f| f.field == "rejected_commands"),
        "tick {tick}: {d:?}"
    );
    let (_, d) = first(Service::Encoder, "encoder.noise_counts=1");
    assert!(d[0].fields.iter().any(|f| f.field == "counts"), "{d:?}");
    // more cylinder leakage: the plant's first integrated period already differs
    let (tick, d) = first(
        Service::PlantSim,
        "hydraulics.cylinder_internal_leak_mm3_s_bar=0.5",
    );
    assert_eq!(tick, 1, "{d:?}");
    assert!(
        d[0].fields.iter().any(|f| f.field == "leakage_mm3_s"),
        "{d:?}"
    );
    // a controller gain changes nothing the plant computes from its recorded inputs
    let r = replay_dir(
        Service::PlantSim,
        &recording(),
        &["controller.smc.lambda_per_s=31".to_string()],
    )
    .expect("replays");
    assert_eq!(r.differing, 0);
}

#[test]
fn plant_sim_on_a_simulated_drive_is_refused_naming_the_backend() {
    let dir = tempfile::tempdir().expect("temp dir");
    for f in ["run.mcap", "profile.resolved.toml"] {
        std::fs::copy(recording().join(f), dir.path().join(f)).expect("copy");
    }
    let profile = dir.path().join("profile.resolved.toml");
    let text = std::fs::read_to_string(&profile).expect("read");
    let edited = text.replace("sim_epos4 = false", "sim_epos4 = true");
    assert_ne!(
        text, edited,
        "the resolved profile names services.sim_epos4"
    );
    std::fs::write(&profile, edited).expect("write");
    let e = replay_dir(Service::PlantSim, dir.path(), &[]).expect_err("refused");
    assert!(
        e.to_string().contains("plant-sim backend is `sim-epos4"),
        "{e}"
    );
}

#[test]
fn bad_input_exits_2_with_a_message() {
    let dir = recording();
    let dir = dir.to_str().expect("utf-8 path");
    let tmp = tempfile::tempdir().expect("temp dir");
    // an MCAP that is not one, beside a valid profile
    let junk = tmp.path().join("junk");
    std::fs::create_dir(&junk).expect("mkdir");
    std::fs::write(junk.join("run.mcap"), b"not an mcap file").expect("write");
    std::fs::copy(
        recording().join("profile.resolved.toml"),
        junk.join("profile.resolved.toml"),
    )
    .expect("copy");
    let missing = tmp.path().join("no-such-run");
    // every channel, no message: the run stopped before its first tick
    let empty = tmp.path().join("empty");
    rewrite(&recording(), &empty, |_, _, _| {}, |_, _| false);
    let cases: [(&[&str], &str); 6] = [
        (&["replay", "gearbox", dir], "gearbox"),
        (
            &["replay", "planner", empty.to_str().unwrap_or("")],
            "no tick to replay",
        ),
        (
            &["replay", "controller", missing.to_str().unwrap_or("")],
            "not a recording",
        ),
        (
            &["replay", "controller", junk.to_str().unwrap_or("")],
            "not an MCAP file",
        ),
        (
            &[
                "replay",
                "controller",
                dir,
                "--set",
                "controller.smc.lambda_per_s=fast",
            ],
            "lambda_per_s",
        ),
        (
            &[
                "replay",
                "controller",
                dir,
                "--set",
                "controller.no_such_key=1",
            ],
            "no_such_key",
        ),
    ];
    for (args, says) in cases {
        let (code, out, err) = polyknee(args);
        assert_eq!(code, 2, "{args:?}: {out}{err}");
        assert!(
            err.contains(says),
            "{args:?}: stderr does not say `{says}`: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// Writes `src`'s recording again into `dst` (with its profile), with `alter` applied to each
/// channel's schema name and metadata and `edit` to each message (dropped when it says false).
fn rewrite(
    src: &Path,
    dst: &Path,
    alter: impl Fn(&str, &mut String, &mut BTreeMap<String, String>),
    edit: impl Fn(&str, &mut serde_json::Value) -> bool,
) {
    let rec = read_recording(src.join("run.mcap")).expect("reads");
    std::fs::create_dir_all(dst).expect("mkdir");
    std::fs::copy(
        src.join("profile.resolved.toml"),
        dst.join("profile.resolved.toml"),
    )
    .expect("copy profile");
    let file = std::fs::File::create(dst.join("run.mcap")).expect("create");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(file)).expect("writer");
    let mut ids = BTreeMap::new();
    for c in &rec.channels {
        let (mut schema, mut meta) = (c.schema_name.clone(), c.metadata.clone());
        alter(&c.topic, &mut schema, &mut meta);
        // the messages are written back as JSON (the reader decodes CDR and JSON alike), so
        // the copy is a recording of the pre-CDR kind whatever the source was
        let sid = w.add_schema(&schema, "jsonschema", b"{}").expect("schema");
        let id = w
            .add_channel(sid, &c.topic, "json", &meta)
            .expect("channel");
        ids.insert(c.topic.clone(), id);
    }
    w.write_metadata(&mcap::records::Metadata {
        name: "polyknee".into(),
        metadata: rec.metadata.clone(),
    })
    .expect("metadata");
    for (i, m) in rec.messages.iter().enumerate() {
        let mut data = m.data.clone();
        if !edit(&m.topic, &mut data) {
            continue;
        }
        let header = mcap::records::MessageHeader {
            channel_id: ids[&m.topic],
            sequence: i as u32,
            log_time: m.log_time_ns,
            publish_time: m.log_time_ns,
        };
        let bytes = serde_json::to_vec(&data).expect("json");
        w.write_to_known_channel(&header, &bytes).expect("message");
    }
    w.finish().expect("finish");
}

#[test]
fn a_recording_of_an_older_message_version_is_named_not_a_panic() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let status = polyknee_common::topics::CONTROLLER_STATUS.name;
    // a versioned recording whose status channel is of an older version
    let old = tmp.path().join("old-version");
    rewrite(
        &recording(),
        &old,
        |topic, _, meta| {
            if topic == status {
                meta.insert("type_name".into(), "polyknee::ControllerStatus/v1".into());
            }
        },
        |_, _| true,
    );
    match replay_dir(Service::Controller, &old, &[]) {
        Err(ReplayError::OldVersion {
            topic, recorded, ..
        }) => {
            assert_eq!(
                (topic.as_str(), recorded.as_str()),
                (status, "polyknee::ControllerStatus/v1")
            );
        }
        other => panic!("expected an old-version error, got {other:?}"),
    }
    // the planner does not read that channel: it still replays
    let p = replay_dir(Service::Planner, &old, &[]).expect("planner replays");
    assert_eq!(p.differing, 0);
    let (code, out, err) = polyknee(&["replay", "controller", old.to_str().unwrap_or("")]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(
        err.contains("older message version") && err.contains("/v1"),
        "{err}"
    );

    // a recording from before versions were recorded, with a field of another layout
    let unversioned = tmp.path().join("unversioned");
    rewrite(
        &recording(),
        &unversioned,
        |_, _, meta| {
            meta.remove("type_name");
        },
        |topic, data| {
            if topic == status
                && let Some(o) = data.as_object_mut()
                && let Some(v) = o.remove("speed_cmd_rpm")
            {
                o.insert("speed_rpm".into(), v);
            }
            true
        },
    );
    let e = replay_dir(Service::Controller, &unversioned, &[]).expect_err("cannot decode");
    assert!(
        matches!(e, ReplayError::Undecodable { .. }) && e.to_string().contains("older one"),
        "{e}"
    );
    // an altered schema name is another message too
    let renamed = tmp.path().join("renamed");
    rewrite(
        &recording(),
        &renamed,
        |topic, schema, meta| {
            if topic == status {
                *schema = "polyknee.ControllerStatusV1".into();
                meta.remove("type_name");
            }
        },
        |_, _| true,
    );
    let e = replay_dir(Service::Controller, &renamed, &[]).expect_err("another schema");
    assert!(matches!(e, ReplayError::OldVersion { .. }), "{e}");
}
