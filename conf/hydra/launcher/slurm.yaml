# Sweep jobs as a SLURM job array (Hydra's submitit launcher), one job per array task:
#   python experiments/optimize.py -m hydra/launcher=slurm \
#       hydra.launcher.partition=<your partition> window.size=3,11,21,41
# Run it on the cluster's login node from the repository root with the venv active; the
# jobs re-use that Python (sys.executable), so the venv must live on a shared filesystem.
# The command waits until every job has finished (keep it in tmux/screen). Job folders are
# the same as for a local sweep; submitit's logs go to <sweep dir>/.submitit/<job id>/.
# Every value below can be overridden: hydra.launcher.<key>=<value>. See docs/launchers.md.
defaults:
  - submitit_slurm
  - _self_

partition: null        # SLURM partition (sbatch --partition); null = the cluster's default
timeout_min: 60        # wall-clock limit per job [min] (sbatch --time)
cpus_per_task: 1       # cores per job (sbatch --cpus-per-task); raise with TORCH_DEMOOPT_THREADS
mem_gb: 4              # memory per job [GB] (sbatch --mem)
gpus_per_node: null    # e.g. 1 together with device=cuda
tasks_per_node: 1      # one Hydra job per SLURM task; keep 1
nodes: 1
array_parallelism: 64  # jobs of the sweep running at the same time (sbatch --array=...%64)
account: null          # sbatch --account, if your cluster bills by account
qos: null              # sbatch --qos
setup: null            # shell lines run before the job, e.g. ["module load cuda/12.1"]
additional_parameters: {}   # any other sbatch option, e.g. {mail-type: END}
