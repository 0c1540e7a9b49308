"""The stage refiner (paper App. A.4): actor context c_t, chunk labels, chunk replay, the actor and the Q_task /
Q_ic critics, their losses, and the learner that updates them."""
