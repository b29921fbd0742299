# tf2's transform message, as /tf and /tf_static carry it
geometry_msgs/TransformStamped[] transforms
