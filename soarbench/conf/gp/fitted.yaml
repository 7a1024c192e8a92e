# Fitted by: soarbench fit-hypers runs/initial2/paper-egp_full-c6297f0a/0 --n-starts 2 --seed 0
# Run 112a35ae34fd (egp_full, seed 1000, 1304 points), commit f0a42fe28f91732cd92dcb29ed6f86c464801720; NLML 8734.1
# Paper 3.1: fitted offline by minimising the NLML on the final training inputs and targets of an
# initial egp_full run (tuning seed 1000, 50 episodes, default GP but noise_var 1e5, command:
# soarbench train agent=egp_full seed=1000 gp.noise_var=1e5 runs_dir=runs/initial2).
name: fitted
length_scales: [64.72480594190286, 0.31473098668105975, 5.254954163997159, 3.443833788567814, 2.434914041525949]
signal_var: 516740.5830734788
# The fit gave noise_var 8560.98; raised to 1e5 (DECISION, docs/tuning/README.md): below about
# sigma_n = 0.3 sigma_f a target move overshoots the value at the next state and the targets diverge.
noise_var: 1.0e5
