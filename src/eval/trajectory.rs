//! Turning predicted velocities into a 2-D trajectory.

/// Integrates per-sample horizontal velocities into positions, starting at `start`.
///
/// Forward Euler on the sample's own time step, as RoNIN does (`cumsum(v[:-1] * dt)`): the velocity
/// at sample `i` moves the position from `t[i]` to `t[i+1]`. Returns one position per timestamp.
pub fn integrate_velocity(times: &[f64], velocity: &[[f64; 2]], start: [f64; 2]) -> Vec<[f64; 2]> {
    assert_eq!(times.len(), velocity.len(), "one velocity per timestamp");
    let mut positions = Vec::with_capacity(times.len());
    let mut p = start;
    for i in 0..times.len() {
        positions.push(p);
        if i + 1 < times.len() {
            let dt = times[i + 1] - times[i];
            p = [p[0] + velocity[i][0] * dt, p[1] + velocity[i][1] * dt];
        }
    }
    positions
}

/// Cumulative ground-truth path length at each sample (metres), starting at 0.
pub fn cumulative_path_length(positions: &[[f64; 2]]) -> Vec<f64> {
    let mut out = Vec::with_capacity(positions.len());
    let mut total = 0.0;
    for (i, p) in positions.iter().enumerate() {
        if i > 0 {
            total += distance(*p, positions[i - 1]);
        }
        out.push(total);
    }
    out
}

pub fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}
