"""rosbag2 MCAP bags: generic reading (:mod:`.read`) and writing (:mod:`.write`), and the hopper's
episode format on top (:mod:`.rollout` writes and reads rollout bags, :mod:`.episodes` cuts a recording
into episodes)."""
