"""The Qualisys (QTM RT) bridge: lab-frame 6-DoF bodies -> vehicle/vision, truth/vehicle, truth/target."""
