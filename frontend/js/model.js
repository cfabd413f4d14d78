// The identified model, for display only: the recruitment curve (IRC) and the Hammerstein model's force
// for a given stimulation sequence (MATH.md section 1). The station's own numerics live in science/;
// this is what the screens draw "model vs data" with.

const horner = (c, u) => {
  let f = 0;
  for (let i = c.length - 1; i >= 0; i -= 1) f = f * u + c[i];
  return f;
};

// The sign changes of f on [a, b], each refined by bisection.
function roots(f, a, b, step) {
  const out = [];
  let x0 = a;
  let f0 = f(a);
  for (let x1 = a + step; x0 < b; x1 = Math.min(b, x1 + step)) {
    const f1 = f(x1);
    if (f0 === 0) out.push(x0);
    else if (f0 * f1 < 0) {
      let lo = x0;
      let hi = x1;
      for (let i = 0; i < 60; i += 1) {
        const mid = 0.5 * (lo + hi);
        if (f(lo) * f(mid) <= 0) hi = mid; else lo = mid;
      }
      out.push(0.5 * (lo + hi));
    }
    x0 = x1;
    f0 = f1;
    if (x1 >= b) break;
  }
  return out;
}

const LIMITS = new WeakMap();
const SCAN_MAX = 1000; // stimulation units: above any device's range

// t_min, t_max and f_max of a polynomial IRC as MATH.md section 1 (and science/irc.py) derive them:
// t_max is the highest critical point (or u_max) on (0, u_max], f_max = p(t_max), t_min the last zero of
// p before t_max (0 if none). The identification report carries them; a model JSON may not.
export function ircLimits(irc) {
  if (irc.kind === "sigmoid") {
    const s = (x) => 1 / (1 + Math.exp(-irc.slope * (x - irc.u50)));
    // where f reaches 0.99 f_max
    const target = 0.99 * (1 - s(irc.t_min)) + s(irc.t_min);
    const tMax = irc.u50 - Math.log(1 / target - 1) / irc.slope;
    return { t_min: irc.t_min, t_max: tMax, f_max: irc.f_max };
  }
  if (irc.t_min != null && irc.t_max != null && irc.f_max != null) {
    return { t_min: irc.t_min, t_max: irc.t_max, f_max: irc.f_max };
  }
  if (LIMITS.has(irc)) return LIMITS.get(irc);
  const c = irc.coefficients;
  const dc = c.slice(1).map((x, k) => (k + 1) * x);
  const top = irc.u_max ?? SCAN_MAX;
  const candidates = roots((u) => horner(dc, u), 0, top, 0.05).filter((u) => u > 0);
  if (irc.u_max != null) candidates.push(irc.u_max);
  let tMax = top;
  let fMax = -Infinity;
  for (const u of candidates) {
    const f = horner(c, u);
    if (f > fMax) { fMax = f; tMax = u; }
  }
  const zeros = roots((u) => horner(c, u), 0, tMax, 0.05).filter((u) => u < tMax);
  const limits = { t_min: zeros.length ? zeros[zeros.length - 1] : 0, t_max: tMax, f_max: fMax };
  LIMITS.set(irc, limits);
  return limits;
}

// IRC force at stimulation u (paper eq. 5): 0 below t_min, f_max from t_max on, the polynomial between;
// the sigmoid as DESIGN.md section 5 defines it.
export function ircForce(irc, u) {
  if (!irc) return NaN;
  if (irc.kind === "sigmoid") {
    if (u < irc.t_min) return 0;
    const s = (x) => 1 / (1 + Math.exp(-irc.slope * (x - irc.u50)));
    return irc.f_max * (s(u) - s(irc.t_min)) / (1 - s(irc.t_min));
  }
  const { t_min: tMin, t_max: tMax, f_max: fMax } = ircLimits(irc);
  if (u < tMin || u <= 0) return 0;
  if (u >= tMax) return fMax;
  return horner(irc.coefficients, u);
}

export function ircCurve(irc, uMax, n = 200) {
  const u = [];
  const f = [];
  for (let i = 0; i <= n; i += 1) {
    const x = (uMax * i) / n;
    u.push(x);
    f.push(ircForce(irc, x));
  }
  return { u, f };
}

// The model's force for stimulation u[k] held over each period (zero-order hold), through the IRC, the
// delay tau and the second-order LAD b0 / (s^2 + a1 s + a0), integrated with RK4 substeps.
export function modelForce(model, u, periodS, substeps = 10) {
  const { irc, lad } = model;
  const tau = model.tau ?? model.tau_s ?? 0;
  const delay = Math.round(tau / periodS);
  const dt = periodS / substeps;
  let x1 = 0; // force
  let x2 = 0; // its derivative
  const out = new Array(u.length);
  const deriv = (a, b, w) => [b, lad.b0 * w - lad.a1 * b - lad.a0 * a];
  for (let k = 0; k < u.length; k += 1) {
    const w = k - delay >= 0 ? ircForce(irc, u[k - delay]) : 0;
    for (let j = 0; j < substeps; j += 1) {
      const k1 = deriv(x1, x2, w);
      const k2 = deriv(x1 + 0.5 * dt * k1[0], x2 + 0.5 * dt * k1[1], w);
      const k3 = deriv(x1 + 0.5 * dt * k2[0], x2 + 0.5 * dt * k2[1], w);
      const k4 = deriv(x1 + dt * k3[0], x2 + dt * k3[1], w);
      x1 += (dt / 6) * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]);
      x2 += (dt / 6) * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]);
    }
    out[k] = x1;
  }
  return out;
}

// f_max of a model: the IRC's f_max times the LAD's static gain b0 / a0 (science/model.py f_max_n).
export function modelFmax(model) {
  if (!model || !model.irc) return null;
  const gain = model.lad ? model.lad.b0 / model.lad.a0 : 1;
  return ircLimits(model.irc).f_max * gain;
}
