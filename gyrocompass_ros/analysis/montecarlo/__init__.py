"""Monte Carlo studies over the batched models: the runs and their seeds (``runs``), the study in
resumable seeded chunks (``study``; the strapdown chunk in ``strapdown_study``), its parameter
grid (``sweep``), the engines that run the chunks (``engines``), the streamed statistics
(``reduce``, ``stats``), the plots (``study_plots``), and the accuracy study over random
headings and swing phases (``accuracy``).  The command is ``analysis.cli.montecarlo``."""
