//! K loops on one network (`[loops]`, `docs/multi-loop.md`): loops that share nothing but an
//! ideal link are each the single-loop run, byte for byte; a shared controller CPU serves the
//! plants first come, first served, so loop k sees the delay of k computations; on 802.11b the
//! loops load one channel and tracking degrades as K grows.

use crate::scenarios::run_bundled_with as run_with;

/// The per-loop fields of a summary (the top level of a single-loop run), without the
/// multi-loop identification fields and `sampling` (a per-loop entry in a multi-loop run,
/// compared on its own where loops have their own policies).
fn loop_fields(v: &serde_json::Value) -> serde_json::Map<String, serde_json::Value> {
    let skip = [
        "kind",
        "seed",
        "duration_s",
        "sampling",
        "kernel",
        "network",
        "nodes",
        "loop",
        "plant",
        "controller",
        "plant_node_id",
        "controller_node_id",
    ];
    v.as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| !skip.contains(&k.as_str()))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect()
}

fn trace_name(k: usize) -> String {
    if k == 1 {
        "trace.csv".into()
    } else {
        format!("trace_loop{k}.csv")
    }
}

#[test]
fn loops_on_an_ideal_link_are_each_the_single_loop_run_byte_for_byte() {
    let (single, single_files) = run_with("pbasc_ideal", "", &[]);
    for layout in ["per_loop", "shared"] {
        let extra = format!("\n[loops]\ncount = 3\ncontroller = \"{layout}\"\ntraces = \"all\"\n");
        let (multi, files) = run_with("pbasc_ideal", &extra, &[]);
        let per_loop = multi["per_loop"].as_array().unwrap();
        assert_eq!(per_loop.len(), 3);
        for k in 1..=3 {
            assert!(
                files[&trace_name(k)] == single_files["trace.csv"],
                "{layout}: loop {k}'s trace differs from the single loop's"
            );
            let samples = if k == 1 {
                "samples.csv".to_string()
            } else {
                format!("samples_loop{k}.csv")
            };
            assert!(
                files[&samples] == single_files["samples.csv"],
                "{layout}: {samples}"
            );
            assert_eq!(
                loop_fields(&per_loop[k - 1]),
                loop_fields(&single),
                "{layout}: loop {k}'s summary"
            );
        }
        let sent = single["samples_sent"].as_u64().unwrap();
        assert_eq!(multi["loops"]["samples_sent"], 3 * sent);
        assert_eq!(multi["energy"]["all_hold"], true);
        // Node names and ids follow docs/multi-loop.md.
        let plant3 = per_loop[2]["plant"].as_str().unwrap();
        assert_eq!(plant3, "plant.3");
        let (ctrl3, id3) = match layout {
            "per_loop" => ("controller.3", 5),
            _ => ("controller", 3),
        };
        assert_eq!(per_loop[2]["controller"], ctrl3);
        assert_eq!(per_loop[2]["controller_node_id"], id3);
    }
}

/// `[loops] sampling` cycles over the loops: with `[fsp, (the scenario's) gamma_d]` on the ideal
/// link, the odd loops are `fsp_ideal` and the even ones `pbasc_ideal`, byte for byte.
#[test]
fn per_loop_sampling_policies_alternate_fsp_and_pbasc_loops() {
    let (pbasc, pbasc_files) = run_with("pbasc_ideal", "", &[]);
    let (fsp, fsp_files) = run_with("fsp_ideal", "", &[]);
    let extra = r#"
[loops]
count = 4
traces = "all"
sampling = [
  { policy = "fsp", period = "10 ms" },
  { policy = "gamma_d", t_min = "10 ms", t_max = "100 ms", delta = "1 ms", p = 0.5, rho = { fraction_of_rho0 = 0.5 } },
]
"#;
    let (multi, files) = run_with("pbasc_ideal", extra, &[]);
    for k in 1..=4usize {
        let (alone, alone_files, policy) = if k % 2 == 1 {
            (&fsp, &fsp_files, "fsp")
        } else {
            (&pbasc, &pbasc_files, "gamma_d")
        };
        let lp = &multi["per_loop"][k - 1];
        assert_eq!(lp["sampling"]["policy"], policy, "loop {k}");
        assert_eq!(
            lp["sampling"], alone["sampling"],
            "loop {k}: policy description"
        );
        assert!(
            files[&trace_name(k)] == alone_files["trace.csv"],
            "loop {k}: not the single {policy} run"
        );
        assert_eq!(loop_fields(lp), loop_fields(alone), "loop {k}'s summary");
    }
    assert_eq!(
        multi["loops"]["samples_sent"],
        2 * fsp["samples_sent"].as_u64().unwrap() + 2 * pbasc["samples_sent"].as_u64().unwrap()
    );
    let csv = std::str::from_utf8(&files["loops.csv"]).unwrap();
    let policies: Vec<&str> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(3).unwrap())
        .collect();
    assert_eq!(policies, ["fsp", "gamma_d", "fsp", "gamma_d"]);
}

/// FSP every 10 ms on an ideal link, three plants sampling at the same instants, one shared
/// controller whose computation takes 1 ms: the three samples wait for each other, first come
/// first served, so the reply to loop k leaves k ms after its sample. Loop k is then the
/// single loop whose controller computes for k ms, byte for byte.
#[test]
fn a_shared_controller_serves_its_plants_in_arrival_order() {
    let cpu = |ms: u32| {
        format!("\n[nodes.controller.controller]\ncompute = {{ constant = \"{ms} ms\" }}\n")
    };
    let shared = format!(
        "{}\n[loops]\ncount = 3\ncontroller = \"shared\"\ntraces = \"all\"\n",
        cpu(1)
    );
    let (multi, files) = run_with("fsp_ideal", &shared, &[]);
    let task = &multi["nodes"]["controller"]["tasks"]["controller"];
    assert_eq!(task["jobs"], 3 * 2000, "3 loops x 20 s / 10 ms");
    // Response times 1, 2 and 3 ms in every period: mean 2 ms, max 3 ms.
    let mean = task["response_time_mean_s"].as_f64().unwrap();
    let max = task["response_time_max_s"].as_f64().unwrap();
    assert!((mean - 2e-3).abs() < 1e-12, "mean response {mean}");
    assert!((max - 3e-3).abs() < 1e-12, "max response {max}");
    for k in 1..=3u32 {
        let (alone, alone_files) = run_with("fsp_ideal", &cpu(k), &[]);
        assert!(
            files[&trace_name(k as usize)] == alone_files["trace.csv"],
            "loop {k} of the shared controller is not the single loop with a {k} ms controller"
        );
        assert_eq!(
            loop_fields(&multi["per_loop"][k as usize - 1]),
            loop_fields(&alone),
            "loop {k}'s summary"
        );
    }
}

fn focus_error(s: &serde_json::Value) -> f64 {
    s["loops"]["tracking_error_vs_yda_rad"]["mean_over_loops"]
        .as_f64()
        .unwrap()
}

/// On 802.11b the loops share the channel: with K = 20 it is busier, the MAC delays are longer
/// and tracking is worse than with K = 1; every loop stays passive, and every packet a loop
/// counts is a packet the MAC counts at that loop's nodes.
#[test]
fn more_loops_on_one_80211b_channel_load_it_and_degrade_tracking() {
    let (one, _) = run_with("multi_loop", "", &["loops.count=1"]);
    let (many, _) = run_with("multi_loop", "", &["loops.count=20"]);
    let busy = |s: &serde_json::Value| {
        s["network"]["total"]["channel_busy_fraction"]
            .as_f64()
            .unwrap()
    };
    let delay = |s: &serde_json::Value| {
        s["network"]["total"]["access_delay_us"]["mean"]
            .as_f64()
            .unwrap()
    };
    assert!(
        busy(&many) > 5.0 * busy(&one),
        "{} vs {}",
        busy(&many),
        busy(&one)
    );
    assert!(delay(&many) > 2.0 * delay(&one));
    assert!(
        focus_error(&many) > 2.0 * focus_error(&one),
        "K = 20: {} rad, K = 1: {} rad",
        focus_error(&many),
        focus_error(&one)
    );
    for s in [&one, &many] {
        assert_eq!(s["energy"]["all_hold"], true);
        let nodes = s["network"]["nodes"].as_array().unwrap();
        for lp in s["per_loop"].as_array().unwrap() {
            let enq = |id: &serde_json::Value| {
                nodes[id.as_u64().unwrap() as usize]["packets"]["enqueued"].clone()
            };
            assert_eq!(lp["samples_sent"], enq(&lp["plant_node_id"]));
            assert_eq!(lp["replies_sent"], enq(&lp["controller_node_id"]));
            let max = lp["joints"][1]["tracking_error_vs_yd_rad"]["max"]
                .as_f64()
                .unwrap();
            assert!(
                max < 2.0,
                "loop {}: unbounded, max |e2| = {max}",
                lp["loop"]
            );
        }
    }
}
