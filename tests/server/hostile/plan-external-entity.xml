<?xml version="1.0"?>
<!DOCTYPE r [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<DRPPlan xmlns="http://www.iredes.org/xml/DrillRig"><IR:PlanName xmlns:IR="http://www.iredes.org/xml">&xxe;</IR:PlanName></DRPPlan>