<?xml version="1.0" encoding="utf-8"?>
<RSIObjects xsi:noNamespaceSchemaLocation="/Roboter/Config/System/Common/Schemes/RSIContext.xsd" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance">
  <RSIObject ObjTypeID="64" ObjType="ETHERNET" ObjID="ETHERNET1">
     <Parameters>
        <Parameter Name="ConfigFile" ParamID="1" ParamValue="ReEntryRsi.xml" IsRuntime="false" />
        <Parameter Name="Timeout" ParamID="1" ParamValue="100" />
        <Parameter Name="Flag" ParamID="4" ParamValue="-1" />
        <Parameter Name="Precision" ParamID="8" ParamValue="4" />
     </Parameters>
  </RSIObject>
  <RSIObject ObjTypeID="27" ObjType="POSCORR" ObjID="POSCORR1">
     <Inputs>
        <Input InIdx="1" OutObjID="ETHERNET1" OutIdx="1" />
        <Input InIdx="2" OutObjID="ETHERNET1" OutIdx="2" />
        <Input InIdx="3" OutObjID="ETHERNET1" OutIdx="3" />
        <Input InIdx="4" OutObjID="ETHERNET1" OutIdx="4" />
        <Input InIdx="5" OutObjID="ETHERNET1" OutIdx="5" />
        <Input InIdx="6" OutObjID="ETHERNET1" OutIdx="6" />
     </Inputs>
     <Parameters>
        <Parameter Name="LowerLimX" ParamID="1" ParamValue="-20.000" />
        <Parameter Name="LowerLimY" ParamID="2" ParamValue="-20.000" />
        <Parameter Name="LowerLimZ" ParamID="3" ParamValue="-20.000" />
        <Parameter Name="UpperLimX" ParamID="4" ParamValue="20.000" />
        <Parameter Name="UpperLimY" ParamID="5" ParamValue="20.000" />
        <Parameter Name="UpperLimZ" ParamID="6" ParamValue="20.000" />
        <Parameter Name="MaxRotAngle" ParamID="7" ParamValue="3.000" />
        <Parameter Name="RefCorrSys" ParamID="1" ParamValue="1" IsRuntime="false" />
     </Parameters>
  </RSIObject>
  <RSIObject ObjTypeID="81" ObjType="POSCORRMON" ObjID="POSCORRMON1">
     <Parameters>
        <Parameter Name="MaxTrans" ParamID="1" ParamValue="34.642" />
        <Parameter Name="MaxRotAngle" ParamID="2" ParamValue="3.000" />
     </Parameters>
  </RSIObject>
  <RSIObject ObjTypeID="33" ObjType="AXISCORR" ObjID="AXISCORR1">
     <Inputs>
        <Input InIdx="1" OutObjID="ETHERNET1" OutIdx="7" />
        <Input InIdx="2" OutObjID="ETHERNET1" OutIdx="8" />
        <Input InIdx="3" OutObjID="ETHERNET1" OutIdx="9" />
        <Input InIdx="4" OutObjID="ETHERNET1" OutIdx="10" />
        <Input InIdx="5" OutObjID="ETHERNET1" OutIdx="11" />
        <Input InIdx="6" OutObjID="ETHERNET1" OutIdx="12" />
     </Inputs>
     <Parameters>
        <Parameter Name="LowerLimA1" ParamID="1" ParamValue="-2.000" />
        <Parameter Name="LowerLimA2" ParamID="2" ParamValue="-2.000" />
        <Parameter Name="LowerLimA3" ParamID="3" ParamValue="-2.000" />
        <Parameter Name="LowerLimA4" ParamID="4" ParamValue="-2.000" />
        <Parameter Name="LowerLimA5" ParamID="5" ParamValue="-2.000" />
        <Parameter Name="LowerLimA6" ParamID="6" ParamValue="-2.000" />
        <Parameter Name="UpperLimA1" ParamID="13" ParamValue="2.000" />
        <Parameter Name="UpperLimA2" ParamID="14" ParamValue="2.000" />
        <Parameter Name="UpperLimA3" ParamID="15" ParamValue="2.000" />
        <Parameter Name="UpperLimA4" ParamID="16" ParamValue="2.000" />
        <Parameter Name="UpperLimA5" ParamID="17" ParamValue="2.000" />
        <Parameter Name="UpperLimA6" ParamID="18" ParamValue="2.000" />
     </Parameters>
  </RSIObject>
  <RSIObject ObjTypeID="82" ObjType="AXISCORRMON" ObjID="AXISCORRMON1">
     <Parameters>
        <Parameter Name="MaxA1" ParamID="1" ParamValue="2.000" />
        <Parameter Name="MaxA2" ParamID="2" ParamValue="2.000" />
        <Parameter Name="MaxA3" ParamID="3" ParamValue="2.000" />
        <Parameter Name="MaxA4" ParamID="4" ParamValue="2.000" />
        <Parameter Name="MaxA5" ParamID="5" ParamValue="2.000" />
        <Parameter Name="MaxA6" ParamID="6" ParamValue="2.000" />
        <Parameter Name="MaxE1" ParamID="7" ParamValue="2.000" />
        <Parameter Name="MaxE2" ParamID="8" ParamValue="2.000" />
        <Parameter Name="MaxE3" ParamID="9" ParamValue="2.000" />
        <Parameter Name="MaxE4" ParamID="10" ParamValue="2.000" />
        <Parameter Name="MaxE5" ParamID="11" ParamValue="2.000" />
        <Parameter Name="MaxE6" ParamID="12" ParamValue="2.000" />
     </Parameters>
  </RSIObject>
  <RSIObject ObjTypeID="18" ObjType="STOP" ObjID="STOP1">
     <Inputs>
        <Input InIdx="1" OutObjID="ETHERNET1" OutIdx="13" />
     </Inputs>
  </RSIObject>
</RSIObjects>
