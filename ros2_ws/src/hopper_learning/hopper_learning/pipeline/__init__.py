"""The whole training procedure of paper Section IV in one command, resumable stage by stage.

Stages (each skipped when it is done, see below):

1. ``ilqr_x01``, ``ilqr_x02``: iLQR optimisation with learned dynamics from x0^1 and x0^2
   (``hopper_learning.loop.optimize``; 50 iterations x 5 rollouts, "Training procedure"). Run in
   parallel, one process each. With ``rest_teacher: true`` (ours) also ``ilqr_x03``: a third teacher
   from standing at rest (``hopper_common.state.X0_REST``), whose rollouts join the data only.
2. ``data``: 5 rollouts of each optimised policy at every Sigma_t = gamma I, gamma in [0, 0.30] by
   0.01, recorded as rollout bags, then the distillation data set read back from the bags
   (``hopper_learning.distill.teacher_bags``).
3. ``networks``: the feedback and the torque network trained on that data (``hopper_learning.distill.training``,
   losses ``eq:loss_nn_feedback``, Adam, batch 1024, lr 1e-3 / 1e-4, 20000 batches), in parallel.
4. ``evaluation``: PHVS (``eq:policy_perf_metric``) of the feedback net, the torque net and the
   iLQR policy from x0^1 and x0^2 under action noise beta ("Comparison of policies on trained
   initial states", fig:result_noise a-b), 10 seeded rollouts each (a noise-free cell's 10 are one
   rollout, run once). With 2 workers the rollouts of the policies other than the feedback net
   begin during stage 3, on the core the torque net's training has finished with; the numbers
   are those of the stage run on its own.

Output folder ``OUT``::

    OUT/pipeline.yaml                 the resolved configuration this run used
    OUT/feedback.policy.safetensors   the feedback network (what policy_node loads)
    OUT/torque.policy.safetensors     the torque network
    OUT/ilqr_x01/, OUT/ilqr_x02/      optimize run folders (and OUT/ilqr_x03/ with rest_teacher): policy.npz (the TVLG policy),
                                      tvlg.policy.safetensors, metrics.csv, summary.json, run.png,
                                      policies/iter_XXX.npz, bags/ (the optimisation's rollouts)
    OUT/data/bags/x0I_gammaG_rR/      the 310 training rollout bags (rosbag2, MCAP)
    OUT/data/dataset.npz              the distillation data set read from them (plain arrays)
    OUT/data/summary.json             rollouts, samples, collapsed rollouts per gamma
    OUT/networks/{feedback_net,torque_net}/  metrics.json (held-out losses), loss_curves.png, *.pt
    OUT/evaluation/phvs_table.{csv,md}, phvs_vs_noise.png, rollouts.csv
    OUT/summary.json, OUT/summary.md  wall time per stage, held-out losses, the PHVS table
    OUT/.stages/<stage>.json          done-markers

OUT holds exactly one ``feedback_net`` and one ``torque_net`` policy file, so ``policy_file:=OUT``
works for policy_node with either kind.

Resumption: a stage is done when its marker exists, records the same stage configuration and the
same runs of the stages it depends on, and all its outputs exist. Otherwise its outputs are removed
and it runs again, and so does every stage depending on it. ``--force STAGE`` (repeatable; ``ilqr``
means every optimisation, ``all`` everything) redoes STAGE and its dependents.

Modules: :mod:`.config` (the resolved configuration), :mod:`.stages` (running and resuming),
:mod:`.outputs` (the PHVS table, summaries, the bundled policy); the command line is
:mod:`hopper_learning.cli.pipeline` (``ros2 run hopper_learning pipeline``)::

    pipeline --out DIR [--fast] [--config pipeline.yaml] [--force STAGE]... [--workers N]
             [--seed S] [--bundle DEST_DIR] [--quiet]

``--fast`` merges the ``fast`` section of the config (fewer iterations, gamma levels, batches and
evaluation rollouts) for demos and CI. ``--bundle DEST_DIR`` also writes the feedback policy with a
compact provenance as ``DEST_DIR/default_feedback.policy.safetensors`` (+ ``.provenance.json``).
"""

