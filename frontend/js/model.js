// The identified model, for display only: the recruitment curve (IRC) and the Hammerstein model's force
// for a given stimulation sequence (MATH.md section 1). The station's own numerics live in science/;
// this is what the screens draw "model vs data" with.

// IRC force at stimulation u: polynomial inside [t_min, t_max], 0 below t_min, f_max above t_max;
// sigmoid as DESIGN.md section 5 defines it.
export function ircForce(irc, u) {
  if (!irc) return NaN;
  if (irc.kind === "sigmoid") {
    if (u < irc.t_min) return 0;
    const s = (x) => 1 / (1 + Math.exp(-irc.slope * (x - irc.u50)));
    return irc.f_max * (s(u) - s(irc.t_min)) / (1 - s(irc.t_min));
  }
  const c = irc.coefficients || [];
  const tMin = irc.t_min ?? -Infinity;
  const tMax = irc.t_max ?? Infinity;
  if (u <= tMin) return 0;
  const x = Math.min(u, tMax);
  let f = 0;
  for (let i = c.length - 1; i >= 0; i -= 1) f = f * x + c[i];
  return Math.max(0, f);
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

// The LAD's static gain b0 / a0 scales the IRC's force; f_max as the identification reports it.
export function modelFmax(model) {
  const irc = model && model.irc;
  return irc ? irc.f_max ?? null : null;
}
