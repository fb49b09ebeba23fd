<?xml version="1.0"?>
<!DOCTYPE DRPPlan SYSTEM "http://attacker.invalid/evil.dtd">
<DRPPlan xmlns="http://www.iredes.org/xml/DrillRig"/>