use pulsefit::physics::*;

fn spec() -> PumpSpec {
    PumpSpec::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/pumps/cbw10.toml"
    ))
    .expect("shipped pump loads")
}

#[test]
fn shipped_pump_geometry_and_orifice() {
    let s = spec();
    let g = s.geometry();
    let d = displacement(&s);
    let a = pulsefit::physics::kinematics::orifice_area_for_pressure(
        &s,
        s.circuit.target_mean_pressure,
    );
    println!(
        "D = {:.4} cm3/rev, Q = {:.3} mL/s, eps = {:.4}, tip land = {:.3} mm, flank land = {:.3} mm, \
         p_b = {:.4} mm, orifice area for 0.5 MPa = {:.5e} m2 (file {:.5e}), leak@0.5MPa = {:.4} mL/s, thresholds = {:?}",
        d * 1e6,
        mean_flow(&s) * 1e6,
        g.contact_ratio,
        g.tip_land * 1e3,
        g.flank_land * 1e3,
        g.p_b * 1e3,
        a,
        s.circuit.orifice_area,
        mean_leakage(&s, 0.5e6, s.clearance.d_gap) * 1e6,
        breakage_thresholds(&s)
    );
    assert!((d * 1e6 - 9.88).abs() < 0.02);
    assert!(g.contact_ratio > 1.2 && g.contact_ratio < 1.5);
    assert!(
        (s.circuit.orifice_area / a - 1.0).abs() < 0.01,
        "orifice_area in the file is stale"
    );
}

#[test]
fn validation_errors_are_one_line() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/data/pumps/cbw10.toml"
    ))
    .unwrap();
    let cases = [
        ("teeth = 10", "teeth = 3", "gear.teeth"),
        ("d_gap = 25.0e-6", "d_gap = -1.0", "clearance.d_gap"),
        ("seal_end_deg = 300.0", "seal_end_deg = 90.0", "casing"),
        ("dedendum_coeff = 1.25", "dedendum_coeff = 0.9", "dedendum"),
        (
            "centre_distance = 30.0e-3",
            "centre_distance = 40.0e-3",
            "centre_distance",
        ),
        (
            "bulk_modulus = 1.5e9",
            "bulk_modulus = 1.5e12",
            "oil.bulk_modulus",
        ),
        ("speed_rpm = 1050.0", "speed_rpm = 1050.0\nfoo = 1", "foo"),
    ];
    for (from, to, needle) in cases {
        assert!(text.contains(from), "{from}");
        let bad = text.replace(from, to);
        let e = PumpSpec::from_toml_str(&bad).expect_err(needle).to_string();
        println!("{e}");
        assert!(e.contains(needle), "{e}");
        assert!(!e.contains('\n'), "multi-line error: {e}");
    }
}
