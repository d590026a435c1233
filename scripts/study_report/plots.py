"""The paper's figures across the cases of a study (figures/*.png)."""

import math

import matplotlib.pyplot as plt
import numpy as np

from .cases import *  # noqa: F401,F403
from .cases import fig_lib
from .measures import *  # noqa: F401,F403

def draw_inserts(ax, case):
    for x, L, D in case.inserts:
        ax.add_patch(plt.Circle((case.x0 + x, L), D / 2, color="lightgrey", ec="black", lw=0.5))


def grid_axes(n, width=2.6, height=3.2):
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False,
                             layout="constrained")
    axes = list(axes.flat)
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def nl_maps(cases, out, written):
    windows = max(c.run.windows() for c in cases)
    fig, axes = plt.subplots(len(cases), windows, figsize=(2.2 * windows, 2.7 * len(cases)),
                             squeeze=False, layout="constrained")
    mesh = None
    for r, c in enumerate(cases):
        for w in range(windows):
            ax = axes[r][w]
            if w >= c.run.windows():
                ax.set_visible(False)
                continue
            mesh = ax.pcolormesh(c.run.x_edges, c.run.y_edges, c.field("fraction_large_of_counts", w),
                                 cmap="viridis", vmin=0.2, vmax=0.8)
            draw_inserts(ax, c)
            t0, t1 = c.spans[w]
            fig_lib.channel_axes(ax, c.run, f"{c.label()}\nt in [{t0:.4g}, {t1:.4g}]")
    if mesh is not None:
        fig.colorbar(mesh, ax=axes, label="n_l of the window's counts", shrink=0.6)
    fig_lib.save(fig, out, "nl_maps.png", written)


def streamlines(cases, out, written):
    fig, axes = grid_axes(len(cases), 3.2, 3.6)
    for ax, c in zip(axes, cases):
        w = c.steady[-1]
        ux, uy = c.field("ux", w), c.field("uy", w)
        mesh = ax.pcolormesh(c.run.x_edges, c.run.y_edges, fig_lib.positive_log10(np.hypot(ux, uy)),
                             cmap="magma", vmin=-3, vmax=0)
        ax.streamplot(c.run.xc, c.run.yc, np.nan_to_num(ux), np.nan_to_num(uy), color="white",
                      density=1.0, linewidth=0.6, arrowsize=0.6)
        draw_inserts(ax, c)
        fig_lib.channel_axes(ax, c.run, c.label())
    fig.colorbar(mesh, ax=list(axes), label="log10 S of the steady mean flow", shrink=0.6)
    fig_lib.save(fig, out, "streamlines.png", written)


def velocity_profiles(cases, out, written):
    panels = [("u_y at x = W: no insert, one insert", lambda c: c.n_inserts <= 1, "uy", 1.0),
              ("u_y at x = W: two inserts", lambda c: c.n_inserts == 2 or c.n_inserts == 0, "uy", 1.0),
              ("u_y at x = W/2: two inserts", lambda c: c.n_inserts == 2, "uy", 0.5),
              ("u_x at x = W/2: two inserts", lambda c: c.n_inserts == 2, "ux", 0.5)]
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.2), layout="constrained")
    for ax, (title, which, name, fraction) in zip(axes, panels):
        for k, c in enumerate(cases):
            if not which(c):
                continue
            w = c.steady[-1]
            i = c.run.column(c.x0 + fraction * c.W)
            ax.plot(c.run.yc, c.field(name, w)[:, i], marker="o", ms=2.5, lw=1, color=f"C{k % 10}",
                    label=f"{c.label()} (x = {c.run.xc[i] - c.x0:g})")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("y / d_p")
        ax.axhline(0, color="grey", lw=0.5)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    axes[0].set_ylabel("steady mean velocity / (g d_p)^(1/2)")
    fig_lib.save(fig, out, "velocity_profiles.png", written)


def shared_limits(arrays, low=2, high=98):
    """Colour limits shared by the cases: percentiles of every finite value."""
    v = np.concatenate([a[np.isfinite(a)].ravel() for a in arrays] or [np.array([0.0, 1.0])])
    return (float(np.percentile(v, low)), float(np.percentile(v, high))) if v.size else (0.0, 1.0)


def shear_temperature(cases, out, written):
    """The paper's figure 6: log10 of the shear rate (of the mean flow), of T
    and of T_y - T_x (bins where T_y <= T_x left blank), each with limits
    shared by the cases."""
    rows = [("shear_rate_of_mean", "log10 shear rate", "viridis"),
            ("T", "log10 T", "inferno"),
            ("Ty_minus_Tx", "log10 (T_y - T_x), blank where <= 0", "cividis")]
    fig, axes = plt.subplots(3, len(cases), figsize=(2.6 * len(cases), 9.5), squeeze=False,
                             layout="constrained")
    for r, (name, label, cmap) in enumerate(rows):
        maps = [fig_lib.positive_log10(c.field(name, c.steady[-1])) for c in cases]
        lo, hi = shared_limits(maps)
        for k, (c, values) in enumerate(zip(cases, maps)):
            ax = axes[r][k]
            mesh = ax.pcolormesh(c.run.x_edges, c.run.y_edges, values, cmap=cmap, vmin=lo, vmax=hi)
            draw_inserts(ax, c)
            fig_lib.channel_axes(ax, c.run, c.label())
        fig.colorbar(mesh, ax=list(axes[r]), label=label, shrink=0.8)
    fig_lib.save(fig, out, "shear_temperature.png", written)


def temperature_midplane(cases, out, written):
    fig, axes = grid_axes(len(cases), 3.6, 3.0)
    for ax, c in zip(axes, cases):
        w = c.steady[-1]
        i = c.run.column(c.x0 + c.W)
        for name, colour in (("T", "black"), ("Tx", "red"), ("Ty", "blue")):
            ax.semilogy(c.run.yc, c.field(name, w)[:, i], color=colour, marker="o", ms=2, lw=1,
                        label=name)
        ax.set_title(f"{c.label()}: x = W", fontsize=8)
        ax.set_xlabel("y / d_p")
        ax.legend(fontsize=6)
    fig_lib.save(fig, out, "temperature_midplane.png", written)


def exit_panels(cases, series, fit_of, what, ylabel, out, name, written):
    """(n_l - n_s)(t) per case, its windows' means with 95% limits and the
    fit b (1 - e^{-at}) where it converged: one panel for one insert, one for
    two, the no-insert case on both. series(c) gives (t, y) or None."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True, layout="constrained")
    for ax, n, title in ((axes[0], 1, "one insert"), (axes[1], 2, "two inserts")):
        for k, c in enumerate([c for c in cases if c.n_inserts in (0, n)]):
            s = series(c)
            if s is None:
                continue
            t, y = s
            colour = f"C{k % 10}"
            ax.plot(t, y, color=colour, alpha=0.25, lw=0.7)
            wm = fig_lib.window_means(c.run, t, y)
            ax.errorbar(wm[:, 0], wm[:, 1], yerr=np.nan_to_num(wm[:, 2]), fmt="o", color=colour,
                        capsize=3, label=f"{c.label()}: window means, 95%")
            fit = fit_of(c)
            if fit["converged"]:
                tt = np.linspace(0, t.max(), 200)
                b, a = fit["b"].value, fit["a"].value
                ax.plot(tt, b * (1 - np.exp(-a * tt)), color=colour,
                        label=f"fit b = {fit['b'].text(2)}, a = {fit['a'].text(2)}")
        ax.set_title(f"{what}: {title} (and no insert)", fontsize=9)
        ax.set_xlabel("t / (d_p / g)^(1/2)")
        ax.axhline(0, color="grey", lw=0.5)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    axes[0].set_ylabel(ylabel)
    fig_lib.save(fig, out, name, written)


def exit_difference(cases, metrics, out, written):
    """The engine's exit region (/observables/exit_difference and its fit)."""
    def series(c):
        s = c.observable("exit_difference")
        return None if s is None else s[:2]
    exit_panels(cases, series, lambda c: metrics[c]["fit"], "exit region", "n_l - n_s", out,
                "exit_difference.png", written)


def exit_stream(cases, metrics, out, written):
    """The stream leaving the slot (measures.exit_stream_series)."""
    exit_panels(cases, exit_stream_series, lambda c: metrics[c]["stream_fit"],
                "the stream leaving the slot",
                f"n_l - n_s, slot width x {STREAM_DEPTH:g} d_p below the plate", out,
                "exit_stream.png", written)


def escape_cdf(cases, out, written):
    """Left: the outward u_x CDFs per species and case (both edges, after
    t = 3), sqrt(g d / 2) marked. Right: the first case's, split by the height
    of the crossing above the surface line (ESCAPE_BANDS)."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), layout="constrained")
    drawn = 0
    for r, c in enumerate(cases):
        if "escapes" not in c.run.file:
            continue
        cdfs, edges = fig_lib.escape_cdfs(c.run, c.run.file["escapes"])
        for k, (species, d, u, v, faster) in enumerate(cdfs):
            axes[0].step(v, np.arange(1, v.size + 1) / v.size, where="post", color=f"C{k}",
                         ls=["-", "--", "-.", ":"][r % 4], lw=1,
                         label=f"{c.label()}: {species}, {faster:.0%} > {u:.2f} ({v.size})")
            if r == 0:
                axes[0].axvline(u, color=f"C{k}", ls=":", lw=1)
            drawn += 1
    if not drawn:
        plt.close(fig)
        note("no escapes in any case: no escape-velocity CDFs")
        return
    first = next(c for c in cases if "escapes" in c.run.file)
    e = first.run.escapes
    t, vx, y, surface, species, edge = (e[k].values for k in ("time", "vx", "y", "surface",
                                                               "species", "edge"))
    outward, height = np.where(edge == 0, -vx, vx), y - surface
    names = e.attrs["species_names"]
    for k, name in enumerate(names):
        for b, (lo, hi) in enumerate(ESCAPE_BANDS):
            v = np.sort(outward[(t >= 3) & (species == k) & (height >= lo) & (height < hi)])
            if v.size:
                axes[1].step(v, np.arange(1, v.size + 1) / v.size, where="post", color=f"C{k}",
                             ls=["-", "--", "-.", ":"][b], lw=1,
                             label=f"{name}, {lo:g} <= y - surface < {hi:g} ({v.size})")
        axes[1].axvline(e.attrs["critical_speeds"][k], color=f"C{k}", ls=":", lw=1)
    axes[1].set_title(f"{first.label()}: by the crossing's height above the surface", fontsize=9)
    for ax in axes:
        ax.set_xlabel("outward u_x / (g d_p)^(1/2) leaving the feed stream (both edges)")
        ax.set_ylabel("CDF")
        ax.legend(fontsize=6)
    fig_lib.save(fig, out, "escape_velocity_cdf.png", written)


def free_surface(cases, out, written):
    """theta per window and side (the report's surface, measures.surface_theta:
    the inserts' room counted as bed), and the surface heights of the last
    window per case with the paper's 12 deg beside them."""
    fig, (ax, prof) = plt.subplots(1, 2, figsize=(12, 4.5), layout="constrained")
    for k, c in enumerate(cases):
        a = c.run.averages
        if a is None:
            continue
        t_mid = 0.5 * (a["t_first"].values + a["t_last"].values)
        sides = np.array([surface_theta(c, w) for w in range(c.run.windows())])
        for s_i, (side, marker) in enumerate((("left", "o"), ("right", "s"))):
            ax.plot(t_mid, sides[:, s_i], marker=marker, color=f"C{k % 10}",
                    ls="-" if side == "left" else "--", label=f"{c.label()} {side}")
        xc, h, _ = surface_heights(c, c.run.windows() - 1)
        prof.plot(c.x0 + xc, h, marker=".", color=f"C{k % 10}", label=c.label())
    ax.axhline(12, color="grey", ls=":", label="paper: ~12 deg")
    ax.set_xlabel("window centre t")
    ax.set_ylabel("theta of the window's mean solids fraction / deg")
    ax.legend(fontsize=6, ncol=2)
    if cases:
        c = cases[0]
        x = np.array([c.x0 + 2.0, c.x0 + c.W - 6.0])
        xc, h, _ = surface_heights(c, c.run.windows() - 1)
        h0 = np.interp(x[0] - c.x0, xc, h)
        prof.plot(x, h0 + np.tan(np.radians(12.0)) * (x - x[0]), color="grey", ls=":",
                  label="12 deg")
    heights = np.concatenate([surface_heights(c, c.run.windows() - 1)[1] for c in cases]) \
        if cases else np.array([])
    if np.isfinite(heights).any():
        prof.set_ylim(np.nanmin(heights) - 2, np.nanmax(heights) + 2)
    prof.set_xlabel("x / d_p")
    prof.set_ylabel("surface height (last window) / d_p")
    prof.legend(fontsize=6)
    fig_lib.save(fig, out, "free_surface_angle.png", written)


def discharge(cases, out, written):
    fig, ax = plt.subplots(figsize=(6.5, 4.5), layout="constrained")
    for k, c in enumerate(cases):
        s = c.observable("discharged_mass")
        if s is not None:
            ax.plot(s[0], s[1], color=f"C{k % 10}", label=c.label())
    ax.set_xlabel("t / (d_p / g)^(1/2)")
    ax.set_ylabel("mass through the slot / rho_p d_p^3")
    ax.legend(fontsize=7)
    fig_lib.save(fig, out, "discharge.png", written)


# ---------------------------------------------------------------------------


def depth_figures(cases, refs, out, written):
    """For each case of the study with runs of its key at another depth in
    the reference study: per-frame series over the case's reach (the depth
    table's quantities; the discharge per unit depth as the mass per depth),
    and the n_l maps of the windows both have, one row per run."""
    from .depth import DEPTH_QUANTITIES, common_spans, matching_windows, per_frame
    pairs = [(c, sorted((r for r in refs if r.key == c.key and r.depth != c.depth),
                        key=lambda r: r.seed)) for c in cases]
    pairs = [(c, rs) for c, rs in pairs if rs]
    if not pairs:
        return
    c, rs = pairs[0]
    runs = rs + [c]
    labels = [f"B = {r.depth:g}, seed {r.seed}" + (f" (to t = {r.reach:g})" if r.partial else "")
              for r in runs]
    names = dict(DEPTH_QUANTITIES)
    panels = ["bulk_solids_fraction", "bed_height", "discharged_mass_per_depth", "theta",
              "exit_difference", "nl_wall", "intensity", "intensity_less_sampling"]
    fig, axes = plt.subplots(2, 4, figsize=(16, 7), layout="constrained")
    end = c.reach if math.isfinite(c.reach) else None
    for k, (r, label) in enumerate(zip(runs, labels)):
        s = dict(per_frame(r))  # the cached series stay as the table read them
        mass = r.observable("discharged_mass")
        if mass is not None and r.depth > 0:
            s["discharged_mass_per_depth"] = (mass[0], mass[1] / r.depth)
        for ax, key in zip(axes.flat, panels):
            if key in s:
                t, v = s[key]
                keep = t <= (end if end is not None else t.max()) + 1e-9
                ax.plot(t[keep], v[keep], color=f"C{k % 10}", lw=1.4 if r is c else 0.9, label=label)
    for ax, key in zip(axes.flat, panels):
        ax.set_title(names.get(key, "mass through the slot per unit depth [m_p / d_p]"), fontsize=8)
        ax.set_xlabel("t / (d_p / g)^(1/2)", fontsize=8)
        for k, (t0, t1) in enumerate(common_spans(c, rs[0])):
            ax.axvspan(t0, t1, color="grey", alpha=0.06 if k % 2 == 0 else 0.12)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{c.key}: B = {c.depth:g} against B = {rs[0].depth:g} (shaded: the depth table's "
                 "spans, the averaging windows up to the last frame)", fontsize=9)
    fig_lib.save(fig, out, "depth_series.png", written)

    common = matching_windows(c, rs[0])
    if not common:
        return
    fig, axes = plt.subplots(len(runs), len(common), figsize=(2.4 * len(common) + 1, 2.8 * len(runs)),
                             squeeze=False, layout="constrained")
    mesh = None
    for i, (r, label) in enumerate(zip(runs, labels)):
        for j, (w, _, (t0, t1)) in enumerate(common):
            wr = next(v for v, (a, b) in enumerate(r.spans) if abs(a - t0) < 1e-6 and abs(b - t1) < 1e-6)
            ax = axes[i][j]
            mesh = ax.pcolormesh(r.run.x_edges, r.run.y_edges, r.field("fraction_large_of_counts", wr),
                                 cmap="viridis", vmin=0.2, vmax=0.8)
            draw_inserts(ax, r)
            fig_lib.channel_axes(ax, r.run, f"{label}\nt in [{t0:.4g}, {t1:.4g}]")
    fig.colorbar(mesh, ax=axes, label="n_l of the window's counts", shrink=0.6)
    fig_lib.save(fig, out, "depth_nl_maps.png", written)
