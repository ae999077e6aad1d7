//! `polyknee tune` through its library entry: bad requests, determinism (same seed, same file,
//! whatever the threads, with and without random rigs), Ctrl-C keeping the best so far, the
//! overlay as a profile and as the base of every scenario giving the figures the search
//! reported, and the validation set kept out of the search.

use std::path::{Path, PathBuf};

use polyknee_common::profile::{Profile, Scenario};
use polyknee_supervisor::rigs::RigSpec;
use polyknee_supervisor::tune::{self, TuneError, TuneOptions};

/// A scenario directory of its own for test `tag`: paper-hardware (followed) and walking-1hz
/// (reported only) from scenarios/.
fn library(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("polyknee-tune-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    for f in ["paper-hardware.toml", "walking-1hz.toml"] {
        std::fs::copy(src.join(f), d.join(f)).expect("copy scenario");
    }
    d
}

fn options(dir: &Path, controller: &str, budget: usize, threads: usize) -> TuneOptions {
    TuneOptions {
        budget,
        seed: 3,
        threads,
        // short runs: error statistics over 10..12 s
        overrides: vec!["run.duration_s=12.0".into()],
        check_rigs: 0,
        ..TuneOptions::new(controller, dir)
    }
}

/// The repository's scenarios/.
fn repo_scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios")
}

fn never() -> bool {
    false
}

#[test]
fn bad_requests_name_the_input_and_the_fix() {
    let dir = library("bad");
    let e = tune::tune(&options(&dir, "lqr", 10, 1), &never, &|_| {}).unwrap_err();
    assert!(matches!(e, TuneError::UnknownController(_)), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("lqr") && msg.contains("smc") && msg.contains("pid"),
        "{msg}"
    );

    let e = tune::tune(&options(&dir, "smc", 0, 1), &never, &|_| {}).unwrap_err();
    assert!(e.to_string().contains("--budget 0"), "{e}");

    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).expect("dir");
    let e = tune::tune(&options(&empty, "smc", 10, 1), &never, &|_| {}).unwrap_err();
    assert!(
        e.to_string().contains("empty") && e.to_string().contains("no *.toml"),
        "{e}"
    );

    let saturating = dir.join("saturating");
    std::fs::create_dir_all(&saturating).expect("dir");
    std::fs::copy(dir.join("walking-1hz.toml"), saturating.join("w.toml")).expect("copy");
    let e = tune::tune(&options(&saturating, "smc", 10, 1), &never, &|_| {}).unwrap_err();
    assert!(matches!(e, TuneError::NothingToFollow(_)), "{e}");

    // the rig flags: too many rigs, a quantile outside (0, 1]
    for (rigs, check_rigs, flag) in [(1001, 0, "--rigs 1001"), (2, 5000, "--check-rigs 5000")] {
        let o = TuneOptions {
            rigs,
            check_rigs,
            ..options(&dir, "smc", 10, 1)
        };
        let e = tune::tune(&o, &never, &|_| {}).unwrap_err().to_string();
        assert!(e.contains(flag) && e.contains("at most 1000"), "{e}");
    }
    for q in [0.0, -0.5, 1.5, f64::NAN] {
        let o = TuneOptions {
            rigs: 2,
            quantile: q,
            ..options(&dir, "smc", 10, 1)
        };
        let e = tune::tune(&o, &never, &|_| {}).unwrap_err();
        assert!(matches!(e, TuneError::Quantile(_)), "{e}");
        assert!(e.to_string().contains("(0, 1]"), "{e}");
    }
    // a missing --validation directory, or the tuning directory itself
    let o = TuneOptions {
        validation: Some(dir.join("no-such-dir")),
        ..options(&dir, "smc", 10, 1)
    };
    let e = tune::tune(&o, &never, &|_| {}).unwrap_err().to_string();
    assert!(
        e.contains("--validation") && e.contains("no-such-dir") && e.contains("no such directory"),
        "{e}"
    );
    let o = TuneOptions {
        validation: Some(dir.clone()),
        ..options(&dir, "smc", 10, 1)
    };
    let e = tune::tune(&o, &never, &|_| {}).unwrap_err();
    assert!(matches!(e, TuneError::ValidationIsTuning(_)), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_same_seed_writes_the_same_file_on_one_thread_or_two_and_it_runs_as_reported() {
    let dir = library("same");
    let a = tune::tune(&options(&dir, "smc", 12, 1), &never, &|_| {}).expect("tune");
    let b = tune::tune(&options(&dir, "smc", 12, 2), &never, &|_| {}).expect("tune");
    let (ta, tb) = (
        tune::overlay::render(&a).expect("render"),
        tune::overlay::render(&b).expect("render"),
    );
    assert_eq!(ta, tb);
    assert!(a.evaluations >= 12 && !a.stopped_early);
    assert_eq!(a.scenarios, ["paper-hardware"]);
    assert_eq!(a.reported_only, ["walking-1hz"]);
    assert_eq!(a.reported.len(), 1);
    // never worse than the defaults it replaces
    assert!(a.best.objective <= a.defaults.objective);

    // the file is a profile: its gains, its provenance
    let file = dir.join("tuned.toml");
    std::fs::write(&file, &ta).expect("write");
    let p = Profile::load(Some(&file), &[]).expect("the overlay loads as a profile");
    for (k, v) in &a.gains {
        assert_eq!(tune::space::current(&p, k), Some(*v), "{k}");
    }
    assert_eq!(p.tuned.controller, "smc");
    assert_eq!(p.tuned.seed, 3);
    assert_eq!(p.tuned.objective, a.best.objective);
    assert_eq!(p.tuned.scenarios, ["paper-hardware"]);

    // as the base of the scenario, the figures the search reported
    let s = Scenario::load_on(
        &dir.join("paper-hardware.toml"),
        Some(&file),
        &["run.duration_s=12.0".into()],
    )
    .expect("scenario over the overlay");
    let rows = polyknee_supervisor::batch::run_batch(&s.profile).expect("batch");
    let r = polyknee_supervisor::scenarios::figures(&s, &s.profile, &rows);
    assert_eq!(r, a.best.results[0]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stop_after_the_first_generation_keeps_the_best_so_far() {
    let dir = library("stop");
    let generations = std::sync::atomic::AtomicUsize::new(0);
    let progress = |_: tune::Progress| {
        generations.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    };
    let stop = || true;
    let r = tune::tune(&options(&dir, "pid", 500, 2), &stop, &progress).expect("tune");
    assert!(r.stopped_early);
    assert_eq!(generations.load(std::sync::atomic::Ordering::Relaxed), 1);
    assert!(
        r.evaluations > 0 && r.evaluations < 500,
        "{}",
        r.evaluations
    );
    assert!(r.best.objective <= r.defaults.objective);
    assert!(
        tune::overlay::render(&r)
            .expect("render")
            .contains("stopped_early = true")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The overlays committed under profiles/tuned/ still give the worst case their provenance
/// records (a model change that moves them shows here: tune again and commit the new files).
#[test]
fn the_committed_tuned_overlays_give_the_figures_they_record() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut files: Vec<PathBuf> = std::fs::read_dir(root.join("profiles/tuned"))
        .expect("profiles/tuned")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(!files.is_empty());
    let all = Scenario::load_dir(&root.join("scenarios"), &[]).expect("scenarios");
    for f in files {
        let p = Profile::load(Some(&f), &[]).expect("tuned overlay");
        let follow: Vec<Scenario> = all
            .iter()
            .filter(|s| p.tuned.scenarios.contains(&s.name))
            .map(|s| Scenario::load_on(&s.path, Some(&f), &[]).expect("scenario"))
            .collect();
        assert_eq!(follow.len(), p.tuned.scenarios.len(), "{}", f.display());
        let gains: Vec<String> = Vec::new();
        let e = tune::evaluate(&follow, &p.tuned.controller, &[], &gains).expect("evaluate");
        let rigs = RigSpec {
            count: p.tuned.rigs as usize,
            seed: p.tuned.rig_seed,
            quantile: p.tuned.quantile,
        };
        let searched = tune::evaluate_on(&follow, &p.tuned.controller, &[], &gains, &rigs)
            .expect("evaluate on the rigs");
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-9);
        assert!(
            close(e.worst_rms_true_error_deg, p.tuned.worst_rms_true_error_deg)
                && close(searched.objective, p.tuned.objective),
            "{}: worst RMS {} (recorded {}), objective {} (recorded {})",
            f.display(),
            e.worst_rms_true_error_deg,
            p.tuned.worst_rms_true_error_deg,
            searched.objective,
            p.tuned.objective
        );
        assert!(p.tuned.objective <= p.tuned.default_objective);
    }
}

/// With no rigs the objective is the scenarios' worst case exactly, whatever the rig seed and
/// quantile say (the committed overlays below check it against the figures they recorded).
#[test]
fn no_rigs_is_the_worst_case_objective_exactly() {
    let dir = library("norigs");
    let follow: Vec<Scenario> = Scenario::load_dir(&dir, &["run.duration_s=12.0".into()])
        .expect("scenarios")
        .into_iter()
        .filter(|s| s.expect_follow)
        .collect();
    let gains = ["controller.smc.lambda_per_s=40.0".to_string()];
    let today = tune::evaluate(&follow, "smc", &[], &gains).expect("evaluate");
    let none = RigSpec {
        count: 0,
        seed: 99,
        quantile: 0.5,
    };
    let on = tune::evaluate_on(&follow, "smc", &[], &gains, &none).expect("evaluate");
    assert_eq!(on, today);
    assert_eq!(today.rms_term_deg, today.worst_rms_true_error_deg);
    // and with rigs, the RMS term is the quantile of the runs' true RMS
    let two = RigSpec {
        count: 4,
        seed: 5,
        quantile: 0.5,
    };
    let rigs = tune::evaluate_on(&follow, "smc", &[], &gains, &two).expect("evaluate");
    assert_eq!(rigs.results.len(), 4 * follow.len());
    let v: Vec<f64> = rigs.results.iter().map(|r| r.rms_true_error_deg).collect();
    assert_eq!(
        rigs.rms_term_deg,
        polyknee_supervisor::rigs::quantile(&v, 0.5)
    );
    assert!(rigs.results.iter().all(|r| r != &today.results[0]));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The tuning loader reads the directory's top-level `*.toml` only: scenarios/validation/ is
/// never searched over, and every validation file is a valid scenario of its own.
#[test]
fn the_validation_set_is_not_read_by_the_tuning_loader() {
    let root = repo_scenarios();
    let library = Scenario::load_dir(&root, &[]).expect("scenarios/");
    let validation = Scenario::load_dir(&root.join("validation"), &[]).expect("validation/");
    assert!(validation.len() >= 4);
    assert!(validation.iter().filter(|s| s.expect_follow).count() >= 4);
    for v in &validation {
        assert!(
            library.iter().all(|s| s.name != v.name && s.path != v.path),
            "{} is in the tuning set",
            v.name
        );
    }
    assert!(
        library
            .iter()
            .all(|s| s.path.parent() == Some(root.as_path()))
    );

    // a search over a library with a validation/ directory in it: searched on the top level,
    // validated on the subdirectory
    let dir = library_with_validation("split");
    let o = TuneOptions {
        check_rigs: 2,
        ..options(&dir, "smc", 2, 2)
    };
    let r = tune::tune(&o, &never, &|_| {}).expect("tune");
    assert_eq!(r.scenarios, ["paper-hardware"]);
    assert_eq!(
        r.validation_dir.as_deref(),
        Some(dir.join("validation").as_path())
    );
    assert_eq!(r.validation_scenarios, ["light-leg-cold"]);
    let v = Scenario::load_dir(&dir.join("validation"), &o.overrides).expect("validation");
    let d = tune::evaluate(&v, "smc", &o.overrides, &[]).expect("evaluate");
    assert_eq!(r.validation.default_deg, Some(d.worst_rms_true_error_deg));
    assert!(r.check.tuned_deg.is_some() && r.check.default_deg.is_some());
    let _ = std::fs::remove_dir_all(&dir);
}

/// [`library`] with scenarios/validation/light-leg-cold.toml in its validation/.
fn library_with_validation(tag: &str) -> PathBuf {
    let dir = library(tag);
    std::fs::create_dir_all(dir.join("validation")).expect("dir");
    std::fs::copy(
        repo_scenarios().join("validation/light-leg-cold.toml"),
        dir.join("validation/light-leg-cold.toml"),
    )
    .expect("copy");
    dir
}

/// See: #23. A tiny search on random rigs writes the same bytes on one thread or two, and its
/// check figure is what `polyknee batch --scenarios DIR --profile FILE --rigs N --rig-seed S`
/// computes.
#[test]
fn a_search_on_random_rigs_writes_the_same_file_on_one_thread_or_two() {
    let dir = library_with_validation("rigs");
    let o = |threads| TuneOptions {
        rigs: 2,
        rig_seed: 4,
        check_rigs: 3,
        ..options(&dir, "smc", 4, threads)
    };
    let a = tune::tune(&o(1), &never, &|_| {}).expect("tune");
    let b = tune::tune(&o(2), &never, &|_| {}).expect("tune");
    let (ta, tb) = (
        tune::overlay::render(&a).expect("render"),
        tune::overlay::render(&b).expect("render"),
    );
    assert_eq!(ta, tb);
    assert_eq!(a.best.results.len(), 2, "paper-hardware × 2 rigs");
    assert_eq!(a.nominal.results.len(), 1);
    assert!(a.best.objective <= a.defaults.objective);

    // outside the scenario directory's top level, which the batch below reads
    std::fs::create_dir_all(dir.join("out")).expect("dir");
    let file = dir.join("out/tuned.toml");
    std::fs::write(&file, &ta).expect("write");
    let p = Profile::load(Some(&file), &[]).expect("the overlay loads as a profile");
    assert_eq!(
        (p.tuned.rigs, p.tuned.rig_seed, p.tuned.quantile),
        (2, 4, 0.9)
    );
    assert_eq!(p.tuned.check_rigs, 3);
    assert_eq!(p.tuned.check_rig_seed, 4 + tune::CHECK_SEED_OFFSET);
    assert_eq!(p.tuned.validation_scenarios, ["light-leg-cold"]);
    assert_eq!(
        p.tuned.worst_rms_true_error_deg,
        a.nominal.worst_rms_true_error_deg
    );

    // the batch's random rigs over the overlay give the check's 90th percentile
    let sets = o(1).overrides;
    let list = Scenario::load_dir_on(&dir, Some(&file), &sets).expect("scenarios");
    let jobs = polyknee_supervisor::scenarios::rig_jobs(
        &list,
        &["smc".to_string()],
        &sets,
        3,
        p.tuned.check_rig_seed,
    )
    .expect("rig jobs");
    let out = polyknee_supervisor::scenarios::run_jobs(&jobs, 2, &|_, _| {}).expect("runs");
    let results: Vec<_> = out.into_iter().map(|(r, _)| r).collect();
    let figures = polyknee_supervisor::scenarios::rig_figures(&results);
    let all = figures.iter().find(|f| f.scenario == "*").expect("overall");
    assert_eq!(all.rigs, 3);
    assert_eq!(
        all.p90_rms_true_error_deg,
        p.tuned.check_rigs_p90_rms_true_error_deg
    );
    assert_eq!(a.check.tuned_deg, Some(all.p90_rms_true_error_deg));
    let _ = std::fs::remove_dir_all(&dir);
}
