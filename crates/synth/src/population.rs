//! The cast: 13 dogs of 11 breeds plus puppies, 23 humans (11 trainers, 12 volunteers), and
//! the session plan (pairs x categories x 3-4 sessions), after the paper's §3 and Table 1.

use crate::script::Side;
use ipet_core::session::{Category, DogInfo, HumanInfo};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Body proportions of a dog, all relative to its standing withers height `h`.
#[derive(Debug, Clone, PartialEq)]
pub struct DogBody {
    /// Standing withers height (m).
    pub h: f64,
    /// Leg length relative to a typical dog (Corgi ~0.62, most ~1).
    pub leg: f64,
    /// Back length (withers to tail base) relative to `h`.
    pub back: f64,
    /// Head size relative to `h` (small dogs have relatively larger heads).
    pub head: f64,
    /// Chest width relative to `h`.
    pub width: f64,
}

/// One dog: identity, body and temperament.
#[derive(Debug, Clone, PartialEq)]
pub struct Dog {
    pub info: DogInfo,
    pub body: DogBody,
    /// Reaction latency to a perceived command, mean (s).
    pub latency: f64,
    /// Top speed (m/s).
    pub max_speed: f64,
    /// Fidgetiness 0..1 (idle wandering, head motion).
    pub energy: f64,
}

/// One human participant.
#[derive(Debug, Clone, PartialEq)]
pub struct Human {
    pub info: HumanInfo,
    pub handedness: Side,
    /// Gesture tempo multiplier.
    pub gesture_speed: f64,
    /// Gesture amplitude multiplier.
    pub amplitude: f64,
    /// Speaking-rate multiplier.
    pub speech_rate: f64,
    /// Probability of giving a command by voice only / gesture only (the rest: both).
    pub p_voice_only: f64,
    pub p_gesture_only: f64,
}

/// Breeds: name, withers height (m), leg, back, head, width.
const BREEDS: [(&str, f64, f64, f64, f64, f64); 11] = [
    ("Pomeranian", 0.22, 0.95, 0.95, 0.62, 0.42),
    ("Toy Poodle", 0.26, 1.05, 0.92, 0.55, 0.36),
    ("Pembroke Welsh Corgi", 0.28, 0.62, 1.45, 0.55, 0.45),
    ("French Bulldog", 0.30, 0.85, 0.95, 0.60, 0.55),
    ("Beagle", 0.37, 0.95, 1.05, 0.48, 0.38),
    ("Shiba Inu", 0.38, 1.0, 1.0, 0.45, 0.36),
    ("Border Collie", 0.51, 1.02, 1.05, 0.40, 0.32),
    ("Golden Retriever", 0.57, 1.0, 1.05, 0.40, 0.34),
    ("Labrador Retriever", 0.57, 1.0, 1.02, 0.41, 0.36),
    ("German Shepherd", 0.61, 1.02, 1.08, 0.40, 0.33),
    ("Bernese Mountain Dog", 0.66, 1.0, 1.02, 0.40, 0.36),
];

const DOG_NAMES: [&str; 13] = [
    "Momo", "Coco", "Hana", "Kuro", "Sora", "Riku", "Luna", "Max", "Taro", "Bella", "Yuki",
    "Pochi", "Mugi",
];

/// The 13 dogs: one per breed (Shiba Inu and Labrador twice: adult and puppy).
pub fn dogs(seed: u64) -> Vec<Dog> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xD065);
    let mut out = Vec::new();
    let mut push = |breed: usize, puppy: bool, rng: &mut ChaCha8Rng| {
        let (name, h, leg, back, head, width) = BREEDS[breed];
        let i = out.len();
        let jitter = |rng: &mut ChaCha8Rng, s: f64| 1.0 + rng.random_range(-s..s);
        let h = if puppy {
            h * 0.55
        } else {
            h * jitter(rng, 0.05)
        };
        let body = DogBody {
            h,
            leg: leg * jitter(rng, 0.03) * if puppy { 0.92 } else { 1.0 },
            back: back * jitter(rng, 0.04) * if puppy { 0.92 } else { 1.0 },
            head: head * jitter(rng, 0.04) * if puppy { 1.25 } else { 1.0 },
            width: width * jitter(rng, 0.04),
        };
        let compliance = if puppy {
            rng.random_range(0.35..0.55)
        } else {
            rng.random_range(0.82..0.97)
        };
        out.push(Dog {
            info: DogInfo {
                id: format!("dog{:02}", i + 1),
                name: DOG_NAMES[i].to_string(),
                breed: if puppy {
                    format!("{name} (puppy)")
                } else {
                    name.to_string()
                },
                puppy,
                compliance,
                withers_height: (h * 1000.0).round() / 1000.0,
            },
            body,
            latency: if puppy {
                rng.random_range(0.8..1.3)
            } else {
                rng.random_range(0.35..0.75)
            },
            max_speed: (2.2 + 9.0 * h).min(7.5) * if puppy { 0.7 } else { 1.0 },
            energy: if puppy {
                rng.random_range(0.7..1.0)
            } else {
                rng.random_range(0.2..0.6)
            },
        });
    };
    for b in 0..BREEDS.len() {
        push(b, false, &mut rng);
    }
    push(5, true, &mut rng); // Shiba Inu puppy
    push(8, true, &mut rng); // Labrador puppy
    out
}

/// The 23 humans: 11 trainers then 12 volunteers.
pub fn humans(seed: u64) -> Vec<Human> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4A11);
    (0..23)
        .map(|i| {
            let trainer = i < 11;
            let female = rng.random_bool(0.5);
            let height = if female {
                rng.random_range(1.52..1.74)
            } else {
                rng.random_range(1.64..1.92)
            };
            let f0 = if female {
                rng.random_range(175.0..250.0)
            } else {
                rng.random_range(95.0..145.0)
            };
            let (pv, pg) = if trainer {
                (rng.random_range(0.15..0.3), rng.random_range(0.15..0.3))
            } else {
                (rng.random_range(0.3..0.5), rng.random_range(0.05..0.15))
            };
            Human {
                info: HumanInfo {
                    id: format!("h{:02}", i + 1),
                    role: if trainer { "trainer" } else { "volunteer" }.into(),
                    height: (height * 1000.0_f64).round() / 1000.0,
                    voice_f0: (f0 * 10.0_f64).round() / 10.0,
                },
                handedness: if rng.random_bool(0.88) {
                    Side::Right
                } else {
                    Side::Left
                },
                gesture_speed: rng.random_range(0.8..1.25),
                amplitude: if trainer {
                    rng.random_range(0.95..1.2)
                } else {
                    rng.random_range(0.8..1.05)
                },
                speech_rate: rng.random_range(0.85..1.2),
                p_voice_only: pv,
                p_gesture_only: pg,
            }
        })
        .collect()
}

/// One planned session.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedSession {
    pub id: String,
    pub dog: usize,
    pub human: usize,
    pub category: Category,
    /// Per-session seed.
    pub seed: u64,
    pub split: &'static str,
}

/// Plan `n` sessions. Pairs follow the paper: each dog works with its trainer (dog i with
/// trainer i, the puppies with volunteers) and with volunteers; each pair does 3-4 sessions of
/// each category. Sessions are drawn round-robin over dogs so that any prefix covers every dog,
/// and every dog gets ~20% of its sessions in `val` (the per-dog 80/20 split).
pub fn plan_sessions(n: usize, seed: u64) -> Vec<PlannedSession> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5E55);
    let n_dogs = 13;
    // Per dog: a list of (human, category) slots, shuffled deterministically.
    let mut slots: Vec<Vec<(usize, Category)>> = (0..n_dogs)
        .map(|d| {
            let mut partners = vec![if d < 11 { d } else { 11 + d % 12 }];
            let v1 = 11 + (d * 5 + 3) % 12;
            if !partners.contains(&v1) {
                partners.push(v1);
            }
            let mut s = Vec::new();
            for &h in &partners {
                for c in Category::ALL {
                    let reps = if rng.random_bool(0.5) { 3 } else { 4 };
                    for _ in 0..reps {
                        s.push((h, c));
                    }
                }
            }
            // Fisher-Yates with the session RNG.
            for i in (1..s.len()).rev() {
                let j = rng.random_range(0..=i);
                s.swap(i, j);
            }
            s
        })
        .collect();
    let mut out = Vec::with_capacity(n);
    let mut per_dog = vec![0usize; n_dogs];
    let mut k = 0usize;
    while out.len() < n {
        let d = k % n_dogs;
        k += 1;
        let idx = per_dog[d];
        per_dog[d] += 1;
        let slot = &mut slots[d];
        if slot.is_empty() {
            continue;
        }
        let (h, c) = slot[idx % slot.len()];
        // Every 5th session of a dog goes to validation (the 4th of each block of 5).
        let split = if idx % 5 == 3 { "val" } else { "train" };
        out.push(PlannedSession {
            id: format!("s{:04}", out.len() + 1),
            dog: d,
            human: h,
            category: c,
            seed: seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(out.len() as u64 + 1),
            split,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cast_matches_the_paper() {
        let d = dogs(1);
        assert_eq!(d.len(), 13);
        let breeds: std::collections::BTreeSet<String> = d
            .iter()
            .map(|x| x.info.breed.replace(" (puppy)", ""))
            .collect();
        assert_eq!(breeds.len(), 11);
        assert_eq!(d.iter().filter(|x| x.info.puppy).count(), 2);
        // Limb length ratio Bernese / Pomeranian ~3 (Appendix D).
        let leg = |x: &Dog| x.body.h * x.body.leg;
        let pom = d.iter().find(|x| x.info.breed == "Pomeranian").unwrap();
        let ber = d
            .iter()
            .find(|x| x.info.breed == "Bernese Mountain Dog")
            .unwrap();
        let r = leg(ber) / leg(pom);
        assert!((2.5..3.6).contains(&r), "ratio {r}");
        let h = humans(1);
        assert_eq!(h.len(), 23);
        assert_eq!(h.iter().filter(|x| x.info.role == "trainer").count(), 11);
    }

    #[test]
    fn plan_covers_dogs_and_splits() {
        let p = plan_sessions(161, 7);
        assert_eq!(p.len(), 161);
        for d in 0..13 {
            let mine: Vec<_> = p.iter().filter(|s| s.dog == d).collect();
            assert!(mine.len() >= 12);
            let val = mine.iter().filter(|s| s.split == "val").count() as f64;
            let frac = val / mine.len() as f64;
            assert!((0.1..0.3).contains(&frac), "dog {d} val frac {frac}");
        }
        assert_eq!(plan_sessions(161, 7), p);
        let cats: std::collections::HashSet<_> =
            plan_sessions(4, 7).iter().map(|s| s.category).collect();
        assert!(!cats.is_empty());
    }
}
