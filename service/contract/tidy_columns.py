"""The tidy columns of sweep results (docs/results.md, "The tidy rows"): the metrics
of one wetting entry, in their order — those picked from the summary, then those derived
from them — those only a breakage run has, the flags. The results table
(models.JobResult) has one typed column for each picked metric."""

PICKED = ("delta_e", "e_before", "e_after", "vertical_strain", "k0_before", "k0_after",
          "k0_eq10_after", "sigma_h_before_mpa", "sigma_h_after_mpa", "n_particles_before",
          "n_particles_after", "n_breakage_events", "fractal_B", "fractal_r2", "a_kn",
          "b_kn", "c_kn", "c_abs_kn", "k0_eq10_abs_after", "mean_fn_before_kn",
          "mean_fn_after_kn", "mean_abs_ft_before_kn", "mean_abs_ft_after_kn",
          "coordination_before", "coordination_after")
DERIVED = ("b_over_a",)    # b_kn / a_kn of the fit after wetting
METRICS = PICKED + DERIVED
BREAKAGE_ONLY = ("n_breakage_events", "fractal_B", "fractal_r2")
FLAGS = ("converged", "n_warnings")
