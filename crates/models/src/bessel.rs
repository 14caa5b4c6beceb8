//! Bessel functions of the first kind J0, J1 for real arguments (Abramowitz & Stegun 9.4.1–9.4.6: rational
//! approximations, |error| ≤ 5e-8 for |x| ≤ 3 and in the asymptotic forms' coefficients beyond).

pub fn j0(x: f64) -> f64 {
    let ax = x.abs();
    if ax <= 3.0 {
        let y = (x / 3.0).powi(2);
        1.0 + y
            * (-2.249_999_7
                + y * (1.265_620_8
                    + y * (-0.316_386_6
                        + y * (0.044_447_9 + y * (-0.003_944_4 + y * 0.000_210_0)))))
    } else {
        let y = 3.0 / ax;
        let f0 = 0.797_884_56
            + y * (-0.000_000_77
                + y * (-0.005_527_40
                    + y * (-0.000_095_12
                        + y * (0.001_372_37 + y * (-0.000_728_05 + y * 0.000_144_76)))));
        // A coefficient of the approximation (Abramowitz & Stegun 9.4.3), not the constant pi/4.
        #[allow(clippy::approx_constant)]
        let t0 = ax - 0.785_398_16
            + y * (-0.041_663_97
                + y * (-0.000_039_54
                    + y * (0.002_625_73
                        + y * (-0.000_541_25 + y * (-0.000_293_33 + y * 0.000_135_58)))));
        f0 * t0.cos() / ax.sqrt()
    }
}

pub fn j1(x: f64) -> f64 {
    let ax = x.abs();
    let v = if ax <= 3.0 {
        let y = (x / 3.0).powi(2);
        ax * (0.5
            + y * (-0.562_499_85
                + y * (0.210_935_73
                    + y * (-0.039_542_89
                        + y * (0.004_433_19 + y * (-0.000_317_61 + y * 0.000_011_09))))))
    } else {
        let y = 3.0 / ax;
        let f1 = 0.797_884_56
            + y * (0.000_001_56
                + y * (0.016_596_67
                    + y * (0.000_171_05
                        + y * (-0.002_495_11 + y * (0.001_136_53 + y * (-0.000_200_33))))));
        let t1 = ax - 2.356_194_49
            + y * (0.124_996_12
                + y * (0.000_056_50
                    + y * (-0.006_378_79
                        + y * (0.000_743_48 + y * (0.000_798_24 + y * (-0.000_291_66))))));
        f1 * t1.cos() / ax.sqrt()
    };
    if x < 0.0 {
        -v
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn match_tabulated_values() {
        // A&S Table 9.1 (and standard tables beyond).
        for (x, a, b) in [
            (0.0, 1.0, 0.0),
            (1.0, 0.765_197_686_6, 0.440_050_585_7),
            (2.5, -0.048_383_776_5, 0.497_094_102_5),
            (5.0, -0.177_596_771_3, -0.327_579_137_6),
            (12.0, 0.047_689_310_8, -0.223_447_104_2),
        ] {
            assert!((j0(x) - a).abs() < 2e-7, "J0({x}) = {} vs {a}", j0(x));
            assert!((j1(x) - b).abs() < 2e-7, "J1({x}) = {} vs {b}", j1(x));
        }
    }
}
