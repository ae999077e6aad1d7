//! The tools `polyknee` links: plot, sweep's lockstep cross-check, and bench's graph.

use polyknee_common::profile::Profile;

use crate::error::CliError;

/// `polyknee plot`: a CSV, or a recording (run directory or .mcap) read back into rows.
pub fn cmd_plot(a: &polyknee_plot::PlotArgs) -> Result<(), CliError> {
    let read = |p: &std::path::Path| -> Result<
        Vec<polyknee_supervisor::record::Row>,
        Box<dyn std::error::Error + Send + Sync>,
    > {
        let r = polyknee_supervisor::replay::load(p)?;
        for cut in &r.cuts {
            eprintln!("polyknee: {cut}");
        }
        if r.truncated {
            eprintln!(
                "polyknee: plotting the {} rows recovered (up to the last complete chunk of each cut file)",
                r.rows.len()
            );
        }
        Ok(r.rows)
    };
    let png = polyknee_plot::plot_main(a, Some(&read)).map_err(CliError::tool)?;
    println!("plot written to {}", png.display());
    Ok(())
}

/// Runs `profile` through the multi-process lockstep graph in a private domain (no recording);
/// returns its rows (the sweep's cross-check).
pub fn lockstep_rows(
    profile: &Profile,
) -> Result<Vec<polyknee_supervisor::record::Row>, polyknee_supervisor::run::RunError> {
    static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let domain = format!("sweep{}_{n}", std::process::id());
    let mut p = profile.clone();
    p.run.lockstep = true;
    p.run.domain = domain.clone();
    // SAFETY: the sweep's checks run one after another on this thread; nothing else reads it.
    unsafe { std::env::set_var(polyknee_runtime::ipc::DOMAIN_ENV, &domain) };
    let work = std::env::temp_dir().join(format!("polyknee-{domain}"));
    let opts = polyknee_supervisor::run::RunOptions {
        profile: p,
        work_dir: work.clone(),
        progress: false,
        record: None,
        csv: None,
        // bounded by the sweep's length
        keep_rows: true,
    };
    let out = polyknee_supervisor::run::run(&opts);
    let _ = std::fs::remove_dir_all(&work);
    out.map(|o| o.rows)
}

/// The graph `polyknee bench faults` injects its faults into: `profile` in real time, the
/// services' pid files and logs in `work_dir`, no recording.
pub fn bench_graph(
    profile: &Profile,
    work_dir: &std::path::Path,
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let opts = polyknee_supervisor::run::RunOptions {
        profile: profile.clone(),
        work_dir: work_dir.to_path_buf(),
        progress: false,
        record: None,
        csv: None,
        keep_rows: false,
    };
    polyknee_supervisor::run::run(&opts)?;
    Ok(())
}
