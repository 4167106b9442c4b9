"""The compression curve (e vs σv) and the stress path (σh vs σv), with the wetting
jumps and the reference curve (the paper's figs. 3, 4, 9, 10)."""

from .figures import _figure, _finite
from .states import _letters, _series_labels, _title_suffix, _wetting

_JUMP_COLOR = "tab:red"
_REF_COLOR = "0.35"


# ----------------------------------------------------------------- compression curves

def _curve_plot(results, kind, ykey, before_key, after_key, ylabel, title):
    fig = _figure(kind)
    ax = fig.add_subplot()
    main_label, ref_label = _series_labels(results)
    comp = results.curves.get("compression", {})
    if len(comp.get("sigma_v_mpa", ())):
        ax.plot(comp["sigma_v_mpa"], comp[ykey], "-o", color="tab:blue", ms=4, lw=1.5,
                label=main_label)
    ref = results.curves.get("reference_compression")
    if ref is not None and len(ref.get("sigma_v_mpa", ())):
        ax.plot(ref["sigma_v_mpa"], ref[ykey], "--s", color=_REF_COLOR, ms=3.5, lw=1.2,
                mfc="none", label=ref_label)
    letters = _letters(results)
    jumps = 0
    for label, w in _wetting(results):
        sv, y0, y1 = w.get("sigma_v_mpa"), w.get(before_key), w.get(after_key)
        if not _finite(sv, y0, y1):
            continue
        jumps += 1
        ax.annotate("", xy=(sv, y1), xytext=(sv, y0),
                    arrowprops=dict(arrowstyle="-|>", color=_JUMP_COLOR, lw=1.6,
                                    shrinkA=0, shrinkB=0, mutation_scale=12))
        ax.plot([sv, sv], [y0, y1], "o", color=_JUMP_COLOR, ms=4, zorder=3)
        # the before letter on the far side of the jump, the after letter beyond its
        # end, so that the two never overlap however small the jump
        up = 1.0 if y1 >= y0 else -1.0
        for y, state, dy in ((y0, f"{label}_before", -up), (y1, f"{label}_after", up)):
            ax.annotate(letters.get(state, ""), (sv, y), xytext=(4, 5 * dy),
                        textcoords="offset points", ha="left", fontsize=9,
                        va="bottom" if dy > 0 else "top", color=_JUMP_COLOR,
                        fontweight="bold")
    if jumps:
        ax.plot([], [], color=_JUMP_COLOR, lw=1.6, marker=">", ms=5,
                label="wetting at constant σv")
    ax.set_xlabel("vertical stress σv [MPa]")
    ax.set_ylabel(ylabel)
    ax.set_title(title + _title_suffix(results))
    sv_all = [float(v) for v in comp.get("sigma_v_mpa", ())]
    if ref is not None:
        sv_all += [float(v) for v in ref.get("sigma_v_mpa", ())]
    sv_all += [float(w["sigma_v_mpa"]) for _l, w in _wetting(results)]
    ax.set_xlim(0.0, 1.08 * max(sv_all) if sv_all else None)
    ax.margins(y=0.08)
    ax.grid(True, alpha=0.3)
    if len(ax.get_legend_handles_labels()[0]) > 1:
        ax.legend(fontsize=8, loc="best")
    return fig


def _compression(results):
    return _curve_plot(results, "compression", "e", "e_before", "e_after",
                       "void ratio e [-]", "Compression curve")


def _stress_path(results):
    return _curve_plot(results, "stress_path", "sigma_h_mpa", "sigma_h_before_mpa",
                       "sigma_h_after_mpa", "horizontal stress σh [MPa]", "Stress path")
