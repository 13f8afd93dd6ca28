"""A Dask cluster of Slurm jobs for demcal's simulations (dask-jobqueue). UNTESTED: no Slurm was available.

    pip install dask-jobqueue
    python docs/examples/slurm_cluster.py      # prints the scheduler's address, keeps the cluster up
    DEMCAL_DASK_SCHEDULER=tcp://… demcal-worker

Each Slurm job is one Dask worker with one thread per core: a Yade run is
single-threaded, so a 32-core job runs 32 simulations at once. The workers
need demcal installed (the same virtual environment on a shared file system,
or the image) and Yade; give each a local scratch folder for its simulations
and its packing cache.
"""

import time

from dask_jobqueue import SLURMCluster

cluster = SLURMCluster(
    queue="compute",                 # the partition
    account="rock-mechanics",        # your allocation
    cores=32, processes=1,           # one Dask worker per job, 32 threads: 32 Yade runs
    memory="64GB",
    walltime="12:00:00",
    job_script_prologue=[
        "source /shared/demcal/.venv/bin/activate",
        "export DEMCAL_WORK_DIR=$TMPDIR/demcal-work DEMCAL_PACKING_CACHE_DIR=$TMPDIR/demcal-packings",
        "export OMP_NUM_THREADS=1",
    ],
    scheduler_options={"port": 8786},
)
cluster.adapt(minimum_jobs=1, maximum_jobs=8)  # grow with the queue of simulations
print(cluster.scheduler_address, flush=True)
while True:
    time.sleep(60)
