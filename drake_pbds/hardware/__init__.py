"""The hardware layer: the controller alone against an iiwa over LCM
(Drake's driver messages), and a simulated station that speaks them."""
