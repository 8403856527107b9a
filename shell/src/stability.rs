//! `shearsim stability-map`: the largest stable time step of each explicit integrator as a function
//! of packing fraction and asphericity, measured, next to the linear estimate from the largest
//! eigenvalue of the contact stiffness.
//!
//! Measured: from a prepared sheared state, a trial runs `steps` steps at dt; it is stable when it
//! finishes without the stability guard stopping it (no step moves a particle by more than the
//! skin relative to the flow, no non-finite value) and with no overlap beyond 0.9 at its end. The
//! largest stable dt is found by bisection in log dt between 1e-3 and 4 (0.8% resolution).
//! Linear estimate: lambda = the largest |eigenvalue| of J = d(M F)/dq, the mobility-weighted
//! Jacobian of the contact forces and torques with respect to (x, y, theta), by power iteration
//! with central-difference products J v. Explicit methods are stable on the negative real axis up
//! to dt lambda = 2 (Euler, Heun) and 2.785 (RK4).

use std::fmt::Write as _;
use std::path::PathBuf;

use shearsim_core::rotation::rotate;
use shearsim_core::shape::Mobility;
use shearsim_core::state::Header;
use shearsim_core::Error;

use crate::engine::{explain, with_engine, Buffers, Engine, Start};
use crate::scene::{Integrator, Scene};

#[derive(Clone, Debug)]
pub struct MapOptions {
    pub integrators: Vec<Integrator>,
    pub alphas: Vec<f64>,
    pub phis: Vec<f64>,
    pub n: usize,
    pub gdot: f64,
    pub steps: u64,
    pub seed: u64,
    pub out: PathBuf,
}

#[derive(Clone, Debug)]
pub struct MapRow {
    pub integrator: Integrator,
    pub alpha: f64,
    pub phi: f64,
    pub lambda_max: f64,
    /// Pairs with crossed spines in the prepared state (flat energy, MODEL.md hazard 1): there
    /// the force is discontinuous and lambda_max is no stiffness.
    pub crossings: u64,
    pub dt_linear: f64,
    /// Largest dt found stable and smallest found unstable (the bracket of the bisection).
    pub dt_stable: f64,
    pub dt_unstable: f64,
}

fn scene(
    o: &MapOptions,
    alpha: f64,
    phi: f64,
    integrator: Integrator,
    dt: f64,
) -> Result<Scene, String> {
    let name = integrator.name();
    Scene::from_toml(&format!(
        "[particles]\nn = {}\nalpha = {alpha}\nphi = {phi}\n[flow]\nkind = \"simple_shear\"\nrate = {}\n\
         [run]\nseed = {}\ndt = {dt}\nintegrator = \"{name}\"\nsteps = 1000000000\n",
        o.n, o.gdot, o.seed
    ))
    .map_err(|e| e.to_string())
}

/// The linear stability limit factor of each method on the negative real axis.
pub fn stability_factor(i: Integrator) -> f64 {
    match i {
        Integrator::Euler | Integrator::Heun => 2.0,
        Integrator::Rk4 => 2.785,
        // Bogacki-Shampine 3(2), third-order solution: |1 + z + z^2/2 + z^3/6| <= 1 to z = -2.51.
        Integrator::Bs23 => 2.513,
        // Implicit Euler is A-stable: no linear limit.
        Integrator::Implicit => f64::INFINITY,
    }
}

/// Largest |eigenvalue| of the mobility-weighted force Jacobian at the engine's current state.
pub fn lambda_max(e: &mut dyn Engine, alpha: f64) -> Result<f64, Error> {
    let n = e.header().n as usize;
    let c = e.columns();
    let (x0, y0, ux0, uy0) = (c.x.to_vec(), c.y.to_vec(), c.ux.to_vec(), c.uy.to_vec());
    let mob: Vec<Mobility> = c
        .diameter
        .iter()
        .map(|&d| Mobility::new(alpha, d))
        .collect();
    // A deterministic start vector with components on every coordinate.
    let mut v: Vec<f64> = (0..3 * n)
        .map(|k| (k as f64 * 0.618_033_988_75).fract() - 0.5)
        .collect();
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    let nv = norm(&v);
    v.iter_mut().for_each(|a| *a /= nv);
    let eps = 1e-6;
    let (mut fx, mut fy, mut tau) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut lambda = 0.0;
    for _ in 0..80 {
        let mut sides = [vec![0.0; 3 * n], vec![0.0; 3 * n]];
        for (side, sign) in sides.iter_mut().zip([1.0, -1.0]) {
            let s = sign * eps;
            e.edit_columns(&mut |c| {
                for i in 0..n {
                    c.x[i] = x0[i] + s * v[i];
                    c.y[i] = y0[i] + s * v[n + i];
                    (c.ux[i], c.uy[i]) = rotate(ux0[i], uy0[i], s * v[2 * n + i]);
                }
            });
            e.forces_into(&mut fx, &mut fy, &mut tau)?;
            for i in 0..n {
                side[i] = fx[i] * mob[i].translational;
                side[n + i] = fy[i] * mob[i].translational;
                side[2 * n + i] = tau[i] * mob[i].rotational;
            }
        }
        let jv: Vec<f64> = sides[0]
            .iter()
            .zip(&sides[1])
            .map(|(a, b)| (a - b) / (2.0 * eps))
            .collect();
        let m = norm(&jv);
        if m.is_nan() || m <= 0.0 {
            break;
        }
        lambda = m;
        v = jv.iter().map(|a| a / m).collect();
    }
    e.edit_columns(&mut |c| {
        c.x.copy_from_slice(&x0);
        c.y.copy_from_slice(&y0);
        c.ux.copy_from_slice(&ux0);
        c.uy.copy_from_slice(&uy0);
    });
    Ok(lambda)
}

struct Prepared {
    header: Header,
    arena: Vec<f64>,
    crossings: u64,
}

fn stable(s: &Scene, start: &Prepared, steps: u64) -> Result<bool, String> {
    let mut bufs = Buffers::holding(s, start.header, &start.arena)?;
    with_engine(s, &mut bufs, Start::AsIs, |e| -> Result<bool, String> {
        match e.steps(steps) {
            Ok(()) => {}
            Err(Error::Unstable { .. } | Error::NonFinite { .. } | Error::Overlap { .. }) => {
                return Ok(false)
            }
            Err(other) => return Err(explain(&other, s)),
        }
        let end = e.observe().map_err(|x| explain(&x, s))?;
        // No new crossed spines, and (where none are crossed, so the largest overlap means
        // something) no overlap beyond 0.9.
        let st = end.stats;
        Ok(st.energy.is_finite()
            && st.crossings <= start.crossings
            && (st.crossings > 0 || st.max_overlap < 0.9))
    })
    .map_err(|e| explain(&e, s))?
}

/// Measures the map and writes stability.csv and stability.md into `o.out`.
pub fn stability_map(o: &MapOptions) -> Result<(Vec<MapRow>, Vec<PathBuf>), String> {
    std::fs::create_dir_all(&o.out)
        .map_err(|e| format!("cannot create {}: {e}", o.out.display()))?;
    let mut rows = Vec::new();
    for &alpha in &o.alphas {
        for &phi in &o.phis {
            // Prepare: place, then shear with small Euler steps into a steady contact network.
            let prep_scene = scene(o, alpha, phi, Integrator::Euler, 0.005)?;
            let mut bufs = Buffers::for_scene(&prep_scene).map_err(|e| explain(&e, &prep_scene))?;
            let (lambda, crossings) = with_engine(
                &prep_scene,
                &mut bufs,
                Start::Fresh,
                |e| -> Result<(f64, u64), String> {
                    let err = |x| explain(&x, &prep_scene);
                    e.steps(4000).map_err(err)?;
                    let crossings = e.observe().map_err(err)?.stats.crossings;
                    Ok((lambda_max(e, alpha).map_err(err)?, crossings))
                },
            )
            .map_err(|e| explain(&e, &prep_scene))??;
            let start = Prepared {
                header: bufs.header,
                arena: bufs.arena.clone(),
                crossings,
            };
            for &integrator in &o.integrators {
                let trial = |dt: f64| -> Result<bool, String> {
                    stable(&scene(o, alpha, phi, integrator, dt)?, &start, o.steps)
                };
                // Implicit Euler has no linear limit: what stops it is the guard's skin.
                let top = if integrator == Integrator::Implicit {
                    400.0
                } else {
                    4.0
                };
                let (mut lo, mut hi) = (1e-3, top);
                if !trial(lo)? {
                    hi = lo;
                    lo = 0.0;
                } else if trial(hi)? {
                    lo = hi;
                    hi = f64::INFINITY;
                } else {
                    for _ in 0..10 {
                        let mid = (lo * hi).sqrt();
                        if trial(mid)? {
                            lo = mid;
                        } else {
                            hi = mid;
                        }
                    }
                }
                rows.push(MapRow {
                    integrator,
                    alpha,
                    phi,
                    lambda_max: lambda,
                    crossings,
                    dt_linear: stability_factor(integrator) / lambda,
                    dt_stable: lo,
                    dt_unstable: hi,
                });
            }
        }
    }
    let mut csv = String::from(
        "integrator,alpha,phi,crossings,lambda_max,dt_linear,dt_stable,dt_unstable,measured_over_linear\n",
    );
    let mut md = format!(
        "# Largest stable time step\n\nN = {}, gdot = {:e}, {} trial steps from a sheared state (4000 Euler steps of 0.005 after a random start).\n\n\
         A trial is stable when the guard never stops it, no spines cross that were not crossed at its start, and (without crossed spines) no overlap exceeds 0.9. Crossed pairs at the start (MODEL.md hazard 1) are counted: their force jumps at r = 0, so lambda_max there is the finite-difference image of that jump, not a stiffness.\n\n\
         | integrator | alpha | phi | crossed pairs at start | lambda_max | linear dt | measured stable dt | measured / linear |\n|---|---|---|---|---|---|---|---|\n",
        o.n, o.gdot, o.steps
    );
    for r in &rows {
        let name = r.integrator.name();
        let ratio = r.dt_stable / r.dt_linear;
        let ratio_text = if r.crossings > 0 {
            "(crossed spines: no stiffness)".to_string()
        } else if r.dt_linear.is_finite() {
            format!("{ratio:.2}")
        } else {
            "(no linear limit)".to_string()
        };
        let _ = writeln!(
            csv,
            "{name},{},{},{},{:e},{:e},{:e},{:e},{:.4}",
            r.alpha,
            r.phi,
            r.crossings,
            r.lambda_max,
            r.dt_linear,
            r.dt_stable,
            r.dt_unstable,
            ratio
        );
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {:.3} | {:.4} | {:.4} | {ratio_text} |",
            r.alpha, r.phi, r.crossings, r.lambda_max, r.dt_linear, r.dt_stable
        );
    }
    let write = |name: &str, text: &str| -> Result<PathBuf, String> {
        let p = o.out.join(name);
        crate::run::write_atomic(&p, text.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", p.display()))?;
        Ok(p)
    };
    let files = vec![write("stability.csv", &csv)?, write("stability.md", &md)?];
    Ok((rows, files))
}
