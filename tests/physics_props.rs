//! Property tests of the motion model over random geometry (the paper's eqs. 14-15).

use occsim::physics::defaults;
use occsim::physics::motion::analytic_flows;
use occsim::physics::scenario::{Link, Scenario};
use occsim::physics::vibration::Vibration;
use proptest::prelude::*;

fn still(link: Link, speed_kmh: f64, distance_m: f64, offset: [f64; 2], frames: u32) -> Scenario {
    let mut s = defaults::scenario(link);
    s.speed_kmh = speed_kmh;
    s.distance_m = distance_m;
    s.led_offset_m = offset;
    s.frames = frames;
    s.vibration = Vibration::default();
    s
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// With R = I and no vibration the camera's motion in i2v equals the transmitter's in v2i.
    #[test]
    fn i2v_and_v2i_coincide_without_vibration(
        speed in 5.0f64..120.0, distance in 60.0f64..200.0, x in -2.0f64..2.0, y in -1.0f64..1.0, frames in 2u32..800,
    ) {
        let (a, _) = analytic_flows(&still(Link::I2v, speed, distance, [x, y], frames)).unwrap();
        let (b, _) = analytic_flows(&still(Link::V2i, speed, distance, [x, y], frames)).unwrap();
        prop_assert_eq!(a, b);
    }

    /// An on-axis transmitter stays at the principal point.
    #[test]
    fn on_axis_gives_zero_flow(link_i in 0usize..3, speed in 5.0f64..120.0, distance in 40.0f64..200.0) {
        let (_, flows) = analytic_flows(&still(Link::ALL[link_i], speed, distance, [0.0, 0.0], 500)).unwrap();
        prop_assert!(flows.du.iter().chain(&flows.dv).all(|d| d.abs() < 1e-12));
    }

    /// Without vibration the flow is the pinhole's closed form: u - cx = f x / z with
    /// z_k = d - v k / fps, so du_k = f x (1 / z_(k+1) - 1 / z_k), and likewise dv with y.
    #[test]
    fn still_flows_are_the_pinholes_closed_form(
        speed in 5.0f64..120.0, distance in 60.0f64..200.0, x in -2.0f64..2.0, y in -1.0f64..1.0,
    ) {
        let s = still(Link::I2v, speed, distance, [x, y], 1000);
        let (_, flows) = analytic_flows(&s).unwrap();
        let (f_px, v_mps) = (3500.0, speed / 3.6);
        let z = |k: usize| distance - v_mps * k as f64 / 1000.0;
        for k in [0, 499, 998] {
            let by_hand = f_px * (1.0 / z(k + 1) - 1.0 / z(k));
            prop_assert!((flows.du[k] - x * by_hand).abs() < 1e-9, "du_{} {} vs {}", k, flows.du[k], x * by_hand);
            prop_assert!((flows.dv[k] - y * by_hand).abs() < 1e-9, "dv_{} {} vs {}", k, flows.dv[k], y * by_hand);
        }
    }

    /// Right of the axis the image drifts right, faster as the distance shrinks.
    #[test]
    fn off_axis_drifts_outward_faster_when_closer(speed in 10.0f64..120.0, distance in 60.0f64..200.0, x in 0.05f64..2.0) {
        let (_, flows) = analytic_flows(&still(Link::I2v, speed, distance, [x, 0.0], 1000)).unwrap();
        prop_assert!(flows.du.iter().all(|&d| d > 0.0));
        prop_assert!(flows.du.windows(2).all(|w| w[1] > w[0]));
        prop_assert!(flows.dv.iter().all(|d| d.abs() < 1e-12));
    }
}

/// The paper's geometry by hand: 1 m right at 60 m, 30 km/h, 1000 fps, f = 3500 px.
#[test]
fn a_transmitter_one_metre_right_at_60_m_drifts_8_1_millipixels_per_frame() {
    let (_, flows) = analytic_flows(&still(Link::I2v, 30.0, 60.0, [1.0, 0.0], 10)).unwrap();
    assert!((flows.du[0] - 8.103e-3).abs() < 1e-6, "{}", flows.du[0]);
}

#[test]
fn v2v_keeps_an_off_axis_transmitter_still_without_vibration() {
    let (_, flows) = analytic_flows(&still(Link::V2v, 80.0, 30.0, [1.0, 0.5], 1000)).unwrap();
    assert!(flows.du.iter().chain(&flows.dv).all(|d| d.abs() < 1e-12));
}
