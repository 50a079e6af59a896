"""A recorded run of the FUM-Snake 5 stack: its bag written (bag_writer), read whatever state
it is in (bag, with bag_scan, file_scan, mcap_records and losses saying what was read and
lost), rewritten into a standard bag (rewrite; the reindex command) and analysed (figures,
plots and the mock bus's ground truth; the analyze command). Pure: no rclpy; needs no ROS
installation."""
