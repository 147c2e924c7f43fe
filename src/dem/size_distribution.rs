//! Grain-size distributions for polydisperse beds: a Gaussian in diameter truncated to
//! [min, max] (the paper's Table 4: mean 6 mm, sd 0.3 mm, cut at 4.8 and 7.2 mm) or a discrete
//! list of diameters with number fractions. Diameters are drawn **by number**, seeded, by
//! rejection from the untruncated Gaussian (Box–Muller on a ChaCha stream: the same seed gives the
//! same diameters on every machine).

use rand::Rng;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum SizeDistribution {
    Mono {
        diameter: f64,
    },
    TruncatedGaussian {
        mean: f64,
        sd: f64,
        min: f64,
        max: f64,
    },
    Discrete {
        diameters: Vec<f64>,
        fractions: Vec<f64>,
    },
}

fn standard_normal_pdf(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt()
}
fn standard_normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

impl SizeDistribution {
    pub fn validate(&self) -> Result<(), String> {
        match self {
            SizeDistribution::Mono { diameter } if *diameter > 0.0 => Ok(()),
            SizeDistribution::Mono { diameter } => Err(format!("diameter {diameter} must be > 0")),
            SizeDistribution::TruncatedGaussian { mean, sd, min, max } => {
                if !(*mean > 0.0 && *sd >= 0.0 && *min > 0.0 && min < max) {
                    return Err(format!(
                        "truncated Gaussian needs mean > 0, sd ≥ 0 and 0 < min < max (got mean {mean}, sd {sd}, min {min}, max {max})"
                    ));
                }
                if mean < min || mean > max {
                    return Err(format!("mean {mean} lies outside the cut [{min}, {max}]"));
                }
                if *sd > 0.0
                    && standard_normal_cdf((max - mean) / sd)
                        - standard_normal_cdf((min - mean) / sd)
                        < 1e-3
                {
                    return Err("the cut keeps less than 0.1 % of the Gaussian".into());
                }
                Ok(())
            }
            SizeDistribution::Discrete {
                diameters,
                fractions,
            } => {
                if diameters.is_empty() || diameters.len() != fractions.len() {
                    return Err(format!(
                        "discrete sizes need as many fractions as diameters (got {} and {})",
                        diameters.len(),
                        fractions.len()
                    ));
                }
                if diameters.iter().any(|d| !(*d > 0.0)) || fractions.iter().any(|f| !(*f > 0.0)) {
                    return Err("diameters and fractions must be > 0".into());
                }
                let total: f64 = fractions.iter().sum();
                if (total - 1.0).abs() > 1e-9 {
                    return Err(format!("number fractions sum to {total}, not 1"));
                }
                Ok(())
            }
        }
    }

    pub fn smallest(&self) -> f64 {
        match self {
            SizeDistribution::Mono { diameter } => *diameter,
            SizeDistribution::TruncatedGaussian { sd, mean, min, .. } => {
                if *sd > 0.0 {
                    *min
                } else {
                    *mean
                }
            }
            SizeDistribution::Discrete { diameters, .. } => {
                diameters.iter().cloned().fold(f64::INFINITY, f64::min)
            }
        }
    }

    pub fn largest(&self) -> f64 {
        match self {
            SizeDistribution::Mono { diameter } => *diameter,
            SizeDistribution::TruncatedGaussian { sd, mean, max, .. } => {
                if *sd > 0.0 {
                    *max
                } else {
                    *mean
                }
            }
            SizeDistribution::Discrete { diameters, .. } => {
                diameters.iter().cloned().fold(0.0, f64::max)
            }
        }
    }

    /// The k-th raw moment E[d^k] by number, exact.
    pub fn moment(&self, k: i32) -> f64 {
        match self {
            SizeDistribution::Mono { diameter } => diameter.powi(k),
            SizeDistribution::Discrete {
                diameters,
                fractions,
            } => diameters
                .iter()
                .zip(fractions)
                .map(|(d, f)| f * d.powi(k))
                .sum(),
            SizeDistribution::TruncatedGaussian { mean, sd, min, max } => {
                if *sd == 0.0 {
                    return mean.powi(k);
                }
                // Moments of the truncated standard normal on [a, b]: m0 = 1,
                // m_n = (n−1) m_{n−2} + (a^{n−1}φ(a) − b^{n−1}φ(b))/Z.
                let a = (min - mean) / sd;
                let b = (max - mean) / sd;
                let z = standard_normal_cdf(b) - standard_normal_cdf(a);
                let (pa, pb) = (standard_normal_pdf(a), standard_normal_pdf(b));
                let k = k as usize;
                let mut m = vec![1.0; k + 1];
                for n in 1..=k {
                    let previous = if n >= 2 {
                        (n - 1) as f64 * m[n - 2]
                    } else {
                        0.0
                    };
                    m[n] = previous + (a.powi(n as i32 - 1) * pa - b.powi(n as i32 - 1) * pb) / z;
                }
                // E[(μ + σX)^k] by the binomial expansion.
                let mut total = 0.0;
                let mut binom = 1.0;
                for (j, mj) in m.iter().enumerate() {
                    total += binom * mean.powi((k - j) as i32) * sd.powi(j as i32) * mj;
                    binom = binom * (k - j) as f64 / (j + 1) as f64;
                }
                total
            }
        }
    }

    /// Number-mean diameter and standard deviation.
    pub fn mean_and_sd(&self) -> (f64, f64) {
        let m1 = self.moment(1);
        (m1, (self.moment(2) - m1 * m1).max(0.0).sqrt())
    }

    /// Volume-weighted mean diameter E[d⁴]/E[d³] (to be recorded in the bed metadata).
    pub fn volume_weighted_mean(&self) -> f64 {
        self.moment(4) / self.moment(3)
    }

    /// One diameter.
    pub fn sample<R: Rng>(&self, rng: &mut R) -> f64 {
        match self {
            SizeDistribution::Mono { diameter } => *diameter,
            SizeDistribution::Discrete {
                diameters,
                fractions,
            } => {
                let u: f64 = rng.gen();
                let mut acc = 0.0;
                for (d, f) in diameters.iter().zip(fractions) {
                    acc += f;
                    if u < acc {
                        return *d;
                    }
                }
                *diameters.last().unwrap()
            }
            SizeDistribution::TruncatedGaussian { mean, sd, min, max } => {
                if *sd == 0.0 {
                    return *mean;
                }
                loop {
                    let u1: f64 = 1.0 - rng.gen::<f64>();
                    let u2: f64 = rng.gen();
                    let x = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
                    let d = mean + sd * x;
                    if d >= *min && d <= *max {
                        return d;
                    }
                }
            }
        }
    }
}
