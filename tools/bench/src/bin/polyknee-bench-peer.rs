//! `polyknee-bench-peer`: a helper process of `polyknee bench hop|chain|jitter`, started by the
//! bench with its role as JSON (see `polyknee_bench::perf::peer`); not for direct use.

fn main() -> std::process::ExitCode {
    polyknee_bench::perf::peer::peer_main()
}
