//! Short functional runs of each bench: samples are counted and the JSON has its keys. Never
//! an assertion on timing. `cargo test -p polyknee-bench` builds the peer; the start-up bench
//! also needs `polyknee` and the services: `cargo build --workspace --bins`.

use clap::{CommandFactory, Parser};

use polyknee_bench::perf::*;
use polyknee_bench::{BenchCmd, GraphBenchArgs, ProfileArgs};

#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    cmd: PerfCmd,
}

fn parse(args: &str) -> PerfCmd {
    Cli::try_parse_from(std::iter::once("bench").chain(args.split_whitespace()))
        .unwrap_or_else(|e| panic!("`{args}`: {e}"))
        .cmd
}

fn json_keys(v: &impl serde::Serialize, keys: &[&str]) {
    let j = serde_json::to_value(v).unwrap();
    for k in keys {
        assert!(j.get(k).is_some(), "JSON has no `{k}`: {j}");
    }
}

#[test]
fn defaults_parse_and_name_the_measured_configuration() {
    let PerfCmd::Chain(a) = parse("chain") else {
        panic!()
    };
    assert_eq!((a.seconds, a.rate_hz, a.rounds), (10.0, 1000, 2));
    assert_eq!(a.rt.wait, chain::ChainWait::Poll);
    let PerfCmd::Hop(h) = parse("hop --placements cross --transports ours,uds --waits spin") else {
        panic!()
    };
    assert_eq!(
        h.transports,
        vec![peer::Transport::Ours, peer::Transport::Uds]
    );
    assert_eq!(h.placements, vec![hop::HopPlacement::Cross]);
    let PerfCmd::Jitter(j) = parse("jitter --wait block --fifo 0") else {
        panic!()
    };
    assert_eq!(
        (j.seconds, j.rt.fifo, j.rt.wait),
        (600.0, 0, chain::ChainWait::Block)
    );
    assert!(matches!(
        parse("startup --runs 1 --no-record"),
        PerfCmd::Startup(_)
    ));
    // spin on one CPU is not measured: nothing left is an error, not an empty table
    let PerfCmd::Hop(h) = parse("hop --placements same --waits spin") else {
        panic!()
    };
    let e = run_hop(&h).unwrap_err();
    assert!(matches!(e, PerfError::Args(_)), "{e:?}");
    assert!(e.to_string().contains("across CPUs"), "{e}");
}

#[test]
fn hop_counts_every_round_trip_of_every_transport() {
    let PerfCmd::Hop(a) =
        parse("hop --iterations 200 --warmup 20 --rounds 2 --placements none --waits block")
    else {
        panic!()
    };
    let r = run_hop(&a).unwrap();
    assert_eq!(r.variants.len(), 3);
    for v in &r.variants {
        assert_eq!(v.latency.samples, 200, "{:?}", v.transport);
        assert!(v.latency.min_us <= v.latency.p50_us && v.latency.p50_us <= v.latency.max_us);
    }
    json_keys(
        &r.variants[0],
        &["transport", "wait", "placement", "latency", "cpu_pct"],
    );
    json_keys(
        &r.variants[0].latency,
        &["samples", "min_us", "p50_us", "p99_us", "p999_us", "max_us"],
    );
    assert!(hop::hop_table(&r).contains("unix socket"));
}

#[test]
fn chain_counts_periods_of_both_transports_and_reports_the_keys() {
    let PerfCmd::Chain(a) =
        parse("chain --seconds 0.2 --warmup 20 --rounds 1 --placement none --fifo 0 --wait poll")
    else {
        panic!()
    };
    let r = run_chain(&a).unwrap();
    assert_eq!(r.variants.len(), 2);
    for f in &r.variants {
        assert_eq!(f.periods, 200, "{}", f.variant.label());
        assert!(f.latency.samples > 0, "{}", f.variant.label());
        assert!(f.latency.samples as u64 <= f.periods);
        // a wake-up per period, but for the periods an overrun skipped
        assert!(f.lateness.samples > 0 && f.lateness.samples as u64 <= f.periods);
        assert!(f.cpu_pct > 0.0);
    }
    assert_eq!(r.variants[1].variant.transport, peer::Transport::Uds);
    json_keys(
        &r,
        &[
            "p50_us",
            "p99_us",
            "p999_us",
            "max_us",
            "cpu_pct",
            "baseline_p50_us",
            "baseline_p99_us",
            "baseline_cpu_pct",
            "speedup_p50",
            "speedup_p99",
            "jitter_p99_us",
            "misses",
            "lost",
            "variants",
        ],
    );
    let text = chain::chain_text(&r);
    assert!(text.contains("target p50 ≤ 10 µs"), "{text}");
}

#[test]
fn jitter_counts_the_encoder_periods() {
    let PerfCmd::Jitter(a) = parse("jitter --seconds 0.2 --placement none --fifo 0 --wait block")
    else {
        panic!()
    };
    let r = run_jitter(&a).unwrap();
    assert_eq!(r.periods, 200);
    // one wake-up per recorded period (but for those an overrun skipped), each with its gap
    // to the previous one
    assert!(r.lateness.samples as u64 + r.misses >= r.periods);
    assert_eq!(r.period_jitter.samples, r.lateness.samples);
    json_keys(
        &r,
        &[
            "periods",
            "misses",
            "misses_per_100k",
            "jitter_p99_us",
            "lateness",
            "chain",
        ],
    );
}

#[test]
fn startup_sees_the_motor_running_and_the_memory_of_each_service() {
    let PerfCmd::Startup(a) = parse("startup --runs 1 --duration 1 --no-record") else {
        panic!()
    };
    let r = run_startup(&a).unwrap();
    assert_eq!(r.runs.len(), 1);
    assert!(r.runs[0].first_command_ms.is_some(), "{:?}", r.runs[0]);
    for name in [
        "polyknee",
        "encoder",
        "controller",
        "motor",
        "planner",
        "plant-sim",
    ] {
        let m = r.runs[0].memory.get(name);
        assert!(
            m.is_some_and(|m| m.rss_kib > 0 && m.hwm_kib >= m.rss_kib),
            "{name}: {m:?}"
        );
    }
    json_keys(
        &r,
        &[
            "runs",
            "first_command_p50_ms",
            "first_command_max_ms",
            "rss_max_kib",
            "hwm_max_kib",
        ],
    );
}

#[test]
fn raw_iceoryx2_chain_runs_blocking_and_polling() {
    let PerfCmd::Chain(a) = parse(
        "chain --seconds 0.1 --warmup 10 --rounds 1 --placement none --fifo 0 --matrix \
         --matrix-transports raw --matrix-waits block,poll --matrix-placements none --matrix-fifos 0",
    ) else {
        panic!()
    };
    let r = run_chain(&a).unwrap();
    // configuration and baseline, then raw × (block, poll)
    assert_eq!(r.variants.len(), 4);
    for f in &r.variants {
        assert_eq!(f.periods, 100, "{}", f.variant.label());
        assert!(f.latency.samples > 0, "{}", f.variant.label());
        assert!(f.encoder_publish.samples > 0);
    }
    assert!(chain::chain_table(&r.variants).contains("raw iceoryx2, poll"));
}

/// `polyknee bench` as `polyknee` wires it: [`BenchCmd`] with the perf benches flattened in.
#[test]
fn bench_commands_parse_as_polyknee_bench() {
    #[derive(Parser)]
    struct Bench {
        #[command(subcommand)]
        which: BenchCmd,
    }
    let b = Bench::try_parse_from(["bench", "chain", "--json", "--placement", "pair"]).unwrap();
    assert!(matches!(b.which, BenchCmd::Perf(PerfCmd::Chain(ref a)) if a.json));
    let b = Bench::try_parse_from(["bench", "faults", "--runs", "3", "--json"]).unwrap();
    assert!(matches!(
        b.which,
        BenchCmd::Faults {
            args: GraphBenchArgs {
                runs: 3,
                json: true,
                ..
            }
        }
    ));
    let b = Bench::try_parse_from(["bench", "can-loopback", "--rate", "500"]).unwrap();
    assert!(matches!(b.which, BenchCmd::CanLoopback { rate: 500, .. }));
}

/// The shared flags (`GraphBenchArgs`, `ProfileArgs`) keep the spellings, defaults and help
/// texts each subcommand had.
#[test]
fn shared_bench_flags_keep_their_spellings_defaults_and_help() {
    #[derive(Parser)]
    struct Bench {
        #[command(subcommand)]
        which: BenchCmd,
    }
    Bench::command().debug_assert();
    let profile = ProfileArgs {
        profile: Some("p.toml".into()),
        set: vec!["a=1".into(), "b=2".into()],
    };
    let all = "--runs 3 --json --profile p.toml --set a=1 --set b=2";
    let b = Bench::try_parse_from(format!("bench chaos --seed 7 {all}").split(' ')).unwrap();
    let BenchCmd::Chaos { args, seed: 7 } = b.which else {
        panic!("not chaos --seed 7");
    };
    assert_eq!((args.runs, args.json), (3, true));
    assert_eq!(args.profile, profile);
    let b = Bench::try_parse_from(format!("bench faults {all}").split(' ')).unwrap();
    assert!(matches!(b.which, BenchCmd::Faults { ref args } if args.profile == profile));
    let b = Bench::try_parse_from(["bench", "chaos"]).unwrap();
    let BenchCmd::Chaos { args, seed: 1 } = b.which else {
        panic!("chaos defaults");
    };
    assert_eq!(
        args,
        GraphBenchArgs {
            runs: 20,
            json: false,
            profile: ProfileArgs::default()
        }
    );
    let b = Bench::try_parse_from(["bench", "startup", "--profile", "p.toml", "--set", "a=1"]);
    let Ok(Bench {
        which: BenchCmd::Perf(PerfCmd::Startup(a)),
    }) = b
    else {
        panic!("startup");
    };
    assert_eq!((a.runs, a.profile.set.len()), (3, 1));
    // each subcommand's own help for the shared flags
    let mut cmd = Bench::command();
    let help = |cmd: &mut clap::Command, sub: &str, flag: &str| {
        let sub = cmd.find_subcommand_mut(sub).expect(sub);
        sub.build();
        let arg = sub.get_arguments().find(|a| a.get_id() == flag);
        arg.and_then(|a| a.get_help()).map(|h| h.to_string())
    };
    let runs = help(&mut cmd, "faults", "runs");
    assert_eq!(runs.as_deref(), Some("Runs per fault"));
    let runs = help(&mut cmd, "chaos", "runs");
    assert_eq!(runs.as_deref(), Some("Runs (12.5 s each)"));
    let set = help(&mut cmd, "startup", "set");
    assert_eq!(
        set.as_deref(),
        Some("Override a profile value (repeatable), passed on to `polyknee run`")
    );
}
