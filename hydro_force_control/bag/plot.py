"""The standard plots of a recorded (and optionally replayed) run (matplotlib, Agg)."""


from hydro_force_control.plotting import pyplot
import numpy as np


def plot_trace(trace, path, title='', replayed=None):
    """
    Save the standard plots of a recorded run: force, command, position, stabilizer.

    ``replayed`` (a :class:`ReplayResult`) adds the recomputed command and proxy velocity.
    """
    plt = pyplot()
    t = trace.t
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, trace.f_d, 'k--', lw=1, label='target f_d')
    ax[0].plot(t, trace.f, lw=1, label='force f (pressures)')
    if np.isfinite(trace.contact_force).any():
        ax[0].plot(t, trace.contact_force, lw=0.8, alpha=0.7, label='contact force (truth)')
    ax[0].set_ylabel('force [N]')
    ax[1].plot(t, trace.u_cmd, lw=1, label='u recorded')
    if np.isfinite(trace.u_applied).any():
        ax[1].plot(t, trace.u_applied, lw=0.8, alpha=0.7, label='u applied (delayed)')
    if replayed is not None:
        ax[1].plot(t, replayed.u, lw=1, ls='--', label=f'u replayed ({replayed.mode})')
    ax[1].set_ylabel('valve command u')
    ax[2].plot(t, trace.position * 1e3, lw=1, label='position')
    ax[2].set_ylabel('position [mm]')
    ax[3].plot(t, trace.v_x * 1e3, lw=1, label='v_x recorded')
    if replayed is not None:
        ax[3].plot(t, replayed.v_x * 1e3, lw=1, ls='--', label='v_x replayed')
    limited = trace.limited != 0
    if limited.any():
        ax[3].plot(t[limited], trace.v_x[limited] * 1e3, 'r.', ms=2, label='stabilizer limited')
    ax[3].set_ylabel('proxy velocity [mm/s]')
    ax[3].set_xlabel('t [s]')
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc='best', fontsize=8)
    if title:
        ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
