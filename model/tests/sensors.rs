//! Sensor quantisation: encoder counts, the 24-bit counter wrap, ADC and DAC
//! counts, and their inverse scalings.

use hcm_model::sensors::FULL_SCALE_COUNT;
use hcm_model::{HcmConfig, Sensors};

#[test]
fn encoder_counts_quantise_positions_to_one_count() {
    let s = Sensors::from_config(&HcmConfig::shipped());
    // 17-bit encoder on a 10 mm lead: 13 107 200 counts/m.
    assert!((s.counts_per_unit[0] - 13_107_200.0).abs() < 1e-6);
    let q = [0.012345678, -0.1, 0.0, 0.05, 1.234567, -2.0, 0.7, 0.0];
    let counts = s.encoder_counts(&q);
    assert_eq!(counts[0], (0.012345678_f64 * 13_107_200.0).round() as i64);
    let back = s.positions_from_counts(&counts);
    let resolution = s.position_resolution();
    for k in 0..8 {
        assert!(
            (back[k] - q[k]).abs() <= 0.5 * resolution[k] + 1e-15,
            "axis {k}"
        );
    }
    // Distinct positions one count apart give distinct counts.
    let mut q2 = q;
    q2[4] += resolution[4];
    assert_eq!(s.encoder_counts(&q2)[4], counts[4] + 1);
}

#[test]
fn counter_wraps_at_24_bits() {
    assert_eq!(Sensors::wrap_24(0), 0);
    assert_eq!(Sensors::wrap_24(0x7F_FFFF), 0x7F_FFFF);
    assert_eq!(Sensors::wrap_24(0x80_0000), -0x80_0000);
    assert_eq!(Sensors::wrap_24(-1), -1);
    assert_eq!(Sensors::wrap_24(0x100_0005), 5);
}

#[test]
fn adc_quantises_currents_and_saturates() {
    let c = HcmConfig::shipped();
    let s = Sensors::from_config(&c);
    let i = [0.26, -0.26, 1.0, 0.0, 9.999, -20.0, 0.0001, 5.0];
    let counts = s.adc_counts(&i);
    assert_eq!(counts[5], -32767, "saturates at full scale");
    assert_eq!(counts[2], (1.0 / 10.0 * FULL_SCALE_COUNT).round() as i16);
    let back = s.currents_from_adc(&counts);
    let lsb = c.motors.slider.adc_full_scale_current / FULL_SCALE_COUNT;
    for k in [0, 1, 2, 3, 4, 6, 7] {
        assert!((back[k] - i[k]).abs() <= 0.5 * lsb + 1e-15, "axis {k}");
    }
}

#[test]
fn dac_counts_scale_by_the_amplifier_gain() {
    let c = HcmConfig::shipped();
    let s = Sensors::from_config(&c);
    let full = c.drive.dac_full_scale_volts * c.drive.amplifier_gain;
    let u = [full, -full, 0.0, 1.0, 2.0 * full, -3.0, 0.5, -0.5];
    let counts = s.dac_counts(&u);
    assert_eq!(counts[0], 32767);
    assert_eq!(counts[1], -32767);
    assert_eq!(counts[4], 32767, "saturates");
    let back = s.voltages_from_dac(&counts);
    assert!((back[3] - 1.0).abs() <= 0.5 * full / FULL_SCALE_COUNT);
}

#[test]
fn unwrapping_follows_the_counter_across_its_wrap() {
    // A slider moving steadily through several wraps of the 24-bit counter.
    let mut unwrapped: i64 = 0x7F_FF00;
    let mut truth: i64 = unwrapped;
    for _ in 0..200_000 {
        truth += 1_000;
        let raw = Sensors::wrap_24(truth);
        unwrapped = Sensors::unwrap_24(unwrapped, raw);
        assert_eq!(unwrapped, truth);
    }
    // And backwards, through zero and negative counts.
    for _ in 0..400_000 {
        truth -= 997;
        unwrapped = Sensors::unwrap_24(unwrapped, Sensors::wrap_24(truth));
        assert_eq!(unwrapped, truth);
    }
    assert!(
        truth < -(1 << 24),
        "the test crossed the wrap in both directions"
    );
}
