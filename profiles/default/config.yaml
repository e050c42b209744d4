# Workflow profile Snakemake 9 loads by default (`--workflow-profile none` switches it off).
# The greedy scheduler: the default ILP scheduler solves an optimisation problem at every
# scheduling round, which costs more CPU than the small jobs of this workflow (~600 in the demo).
scheduler: greedy
