//! Real-time loop harness (`harness = false`): the controller's sample loop
//! as an integrator would run it on a 2-core machine. The loop thread is
//! pinned to the last core, asks for `SCHED_FIFO` and `mlockall` (and says
//! plainly when the system refuses either), and each period wakes at an
//! absolute deadline (`clock_nanosleep(TIMER_ABSTIME)`), solves the MPC for
//! the closed-loop state of the default fixtures' movements (each movement
//! from a reset workspace, as when a movement begins) and sleeps again.
//! Load threads pinned to the other core churn memory and arithmetic, as the
//! tuner, the plant and other work would.
//!
//! Recorded per cycle: the wake-up latency (actual wake − deadline) and the
//! solve time; a deadline miss is a cycle whose latency plus solve exceeds
//! the period (its command would be late). It prints the distribution of
//! both and writes their histogram (log-count over µs, the OSADL latency
//! plot's form) as an SVG.
//!
//! Run with `cargo bench -p benches --bench rt_loop` (10^6 cycles at 1 kHz,
//! about 17 minutes). Knobs: `RT_PERIOD_US` (1000; 50000 is the robot's
//! sample time), `RT_CYCLES` (1000000), `RT_LOAD_THREADS` (2, on core 0),
//! `RT_XI` (`baseline` or `tuned`), `RT_PRIORITY` (80), `RT_FIGURE` (the
//! SVG's path; default `rt-loop.svg` in the working directory, `benches/`
//! under cargo).
//!
//! Not in this loop: the shared-memory transport of `controller-node` (its
//! round trip is measured by the `live_session` and closed-loop harnesses).

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use controller::mpc::{MpcParams, SolverSettings};
use plotters::prelude::*;

/// `CLOCK_MONOTONIC` now, in ns.
fn now_ns() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// Sleeps until the absolute `CLOCK_MONOTONIC` time `deadline_ns`.
fn sleep_until(deadline_ns: i64) {
    let ts = libc::timespec {
        tv_sec: deadline_ns / 1_000_000_000,
        tv_nsec: deadline_ns % 1_000_000_000,
    };
    // EINTR: sleep again for what is left.
    // SAFETY: clock_nanosleep reads the timespec; the remainder may be null
    // with TIMER_ABSTIME.
    while unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    } == libc::EINTR
    {}
}

/// Asks for `SCHED_FIFO` at `priority` for the calling thread.
fn real_time_priority(priority: i32) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads the param we own; pid 0 is this thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// Locks every present and future page in memory.
fn lock_memory() -> Result<(), String> {
    // SAFETY: mlockall takes flags only.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// Memory and arithmetic churn on `core` until `stop`.
fn load(core: usize, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let _ = common::pin_to_core(core);
        // Larger than the caches, so that it competes for memory too.
        let mut buffer = vec![1u64; 4 << 20];
        let mut sum = 0u64;
        while !stop.load(Ordering::Relaxed) {
            for (k, v) in buffer.iter_mut().enumerate().step_by(8) {
                *v = v.wrapping_mul(6364136223846793005).wrapping_add(k as u64);
                sum = sum.wrapping_add(*v);
            }
        }
        sum
    })
}

/// The value at quantile `q` of sorted `values`.
fn quantile(sorted: &[u32], q: f64) -> u32 {
    if sorted.is_empty() {
        return 0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Counts per 1 µs bin, up to the largest value.
fn histogram(values_ns: &[u32]) -> Vec<u64> {
    let max_us = values_ns.iter().max().map_or(0, |&v| v / 1000) as usize;
    let mut bins = vec![0u64; max_us + 1];
    for &v in values_ns {
        bins[(v / 1000) as usize] += 1;
    }
    bins
}

fn figure(
    path: &str,
    title: &str,
    series: &[(&str, &[u64], RGBColor)],
) -> Result<(), Box<dyn std::error::Error>> {
    let root = SVGBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE)?;
    let x_max = series.iter().map(|s| s.1.len()).max().unwrap_or(1).max(2) as u64;
    let y_max = series
        .iter()
        .flat_map(|s| s.1.iter().copied())
        .max()
        .unwrap_or(1)
        .max(2);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((1u64..x_max).log_scale(), (1u64..y_max * 2).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("µs (1 µs bins)")
        .y_desc("cycles")
        .draw()?;
    for (label, bins, colour) in series {
        let points: Vec<(u64, u64)> = bins
            .iter()
            .enumerate()
            .filter(|(us, count)| *us > 0 && **count > 0)
            .map(|(us, &count)| (us as u64, count))
            .collect();
        let colour = *colour;
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(1)))?
            .label(*label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;
    root.present()?;
    Ok(())
}

fn main() {
    let period_us = common::env_usize("RT_PERIOD_US", 1000).max(1) as i64;
    let cycles = common::env_usize("RT_CYCLES", 1_000_000).max(1);
    let load_threads = common::env_usize("RT_LOAD_THREADS", 2);
    let priority = common::env_usize("RT_PRIORITY", 80) as i32;
    let figure_path = std::env::var("RT_FIGURE").unwrap_or_else(|_| "rt-loop.svg".to_owned());
    let (label, params) = match std::env::var("RT_XI").as_deref() {
        Ok("tuned") => ("tuned", MpcParams::paper_tuned()),
        Ok("baseline") | Err(_) => ("baseline", MpcParams::baseline()),
        Ok(other) => panic!("RT_XI: {other:?} is not baseline or tuned"),
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let loop_core = cores - 1;
    println!(
        "real-time loop: {cycles} cycles of {period_us} µs at the {label} ξ on core {loop_core} of {cores}, {load_threads} load thread(s) on core 0"
    );
    match common::pin_to_core(loop_core) {
        Ok(()) => println!("pinned: core {loop_core}"),
        Err(e) => println!("NOT pinned ({e})"),
    }
    match lock_memory() {
        Ok(()) => println!("mlockall: every page locked"),
        Err(e) => println!("mlockall REFUSED ({e}): page faults may add latency"),
    }
    match real_time_priority(priority) {
        Ok(()) => println!("SCHED_FIFO priority {priority}"),
        Err(e) => println!(
            "SCHED_FIFO REFUSED ({e}): the loop runs under the normal scheduler, so its wake-ups wait behind other threads"
        ),
    }
    let stop = Arc::new(AtomicBool::new(false));
    let loads: Vec<_> = (0..load_threads).map(|_| load(0, stop.clone())).collect();

    let movements = common::movements(40);
    let mut workspace = common::workspace();
    let settings = SolverSettings::default();
    // Allocated before the loop: recording a cycle allocates nothing.
    let mut wake_ns: Vec<u32> = Vec::with_capacity(cycles);
    let mut solve_ns: Vec<u32> = Vec::with_capacity(cycles);
    let mut failed = 0usize;
    let mut overruns = 0usize;
    let period_ns = period_us * 1000;
    let mut deadline = now_ns() + period_ns;
    let started = std::time::Instant::now();
    while solve_ns.len() < cycles {
        common::run_closed_loop(
            params,
            &settings,
            &movements,
            &mut workspace,
            |step, elapsed| {
                if solve_ns.len() >= cycles {
                    return;
                }
                solve_ns.push(u32::try_from(elapsed).unwrap_or(u32::MAX));
                if step.result.is_err() {
                    failed += 1;
                }
                if solve_ns.len() == cycles {
                    return;
                }
                // An overrun skips to the next period that is still ahead.
                let now = now_ns();
                if now > deadline {
                    overruns += 1;
                    deadline += ((now - deadline) / period_ns + 1) * period_ns;
                }
                sleep_until(deadline);
                let woke = now_ns();
                wake_ns.push(u32::try_from(woke - deadline).unwrap_or(u32::MAX));
                deadline += period_ns;
            },
        );
    }
    let wall = started.elapsed();
    stop.store(true, Ordering::Relaxed);
    for l in loads {
        let _ = l.join();
    }

    // Cycle k+1 starts at wake k: its command is late if wake + solve > period.
    let misses = wake_ns
        .iter()
        .zip(&solve_ns[1..])
        .filter(|&(&w, &s)| i64::from(w) + i64::from(s) > period_ns)
        .count();
    let mut wake_sorted = wake_ns.clone();
    wake_sorted.sort_unstable();
    let mut solve_sorted = solve_ns.clone();
    solve_sorted.sort_unstable();
    let us = |ns: u32| f64::from(ns) / 1000.0;
    println!(
        "{} cycles in {:.0} s; failed solves (safe command) {failed}; periods overrun {overruns}; deadline misses (wake + solve > period) {misses}",
        solve_ns.len(),
        wall.as_secs_f64()
    );
    println!("| µs | median | p99 | p99.9 | p99.99 | max |");
    println!("|---|---|---|---|---|---|");
    for (name, sorted) in [("wake-up latency", &wake_sorted), ("solve", &solve_sorted)] {
        println!(
            "| {name} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            us(quantile(sorted, 0.5)),
            us(quantile(sorted, 0.99)),
            us(quantile(sorted, 0.999)),
            us(quantile(sorted, 0.9999)),
            us(*sorted.last().unwrap_or(&0)),
        );
    }
    let wake_bins = histogram(&wake_ns);
    let solve_bins = histogram(&solve_ns);
    let title = format!(
        "{} cycles of {period_us} µs, {label} ξ, {load_threads} load thread(s) on the other core",
        solve_ns.len()
    );
    match figure(
        &figure_path,
        &title,
        &[
            ("wake-up latency", &wake_bins, RGBColor(200, 60, 40)),
            ("solve time", &solve_bins, RGBColor(40, 90, 200)),
        ],
    ) {
        Ok(()) => println!("figure: {figure_path}"),
        Err(e) => println!("figure NOT written: {e}"),
    }
}
