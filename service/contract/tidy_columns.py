"""The tidy columns of sweep results (README "Tidy sweep results"): the metrics of one
wetting entry, in their order, those only a breakage run has, the flags. The results
table (models.JobResult) has one typed column for each."""

METRICS = ("delta_e", "e_before", "e_after", "vertical_strain", "k0_before", "k0_after",
           "k0_eq10_after", "sigma_h_before_mpa", "sigma_h_after_mpa", "n_particles_before",
           "n_particles_after", "n_breakage_events", "fractal_B", "fractal_r2", "a_kn",
           "b_kn", "c_kn")
BREAKAGE_ONLY = ("n_breakage_events", "fractal_B", "fractal_r2")
FLAGS = ("converged", "n_warnings")
