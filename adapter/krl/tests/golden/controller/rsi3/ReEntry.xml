<ETHERNETKRL>
  <CONFIGURATION>
    <EXTERNAL>
      <TYPE>Client</TYPE>
    </EXTERNAL>
    <INTERNAL>
      <ENVIRONMENT>Program</ENVIRONMENT>
      <BUFFERING Limit="16" />
      <BUFFSIZE Limit="16384" />
      <ALIVE Set_Flag="2" />
      <IP>192.168.1.10</IP>
      <PORT>54600</PORT>
      <PROTOCOL>TCP</PROTOCOL>
    </INTERNAL>
  </CONFIGURATION>
  <RECEIVE>
    <XML>
      <ELEMENT Tag="Cmd/@Id" Type="INT" />
      <ELEMENT Tag="Cmd/@Op" Type="STRING" />
      <ELEMENT Tag="Cmd/@Vel" Type="REAL" />
      <ELEMENT Tag="Cmd/@Base" Type="INT" />
      <ELEMENT Tag="Cmd/@Tool" Type="INT" />
      <ELEMENT Tag="Cmd/Axis/@A1" Type="REAL" />
      <ELEMENT Tag="Cmd/Axis/@A2" Type="REAL" />
      <ELEMENT Tag="Cmd/Axis/@A3" Type="REAL" />
      <ELEMENT Tag="Cmd/Axis/@A4" Type="REAL" />
      <ELEMENT Tag="Cmd/Axis/@A5" Type="REAL" />
      <ELEMENT Tag="Cmd/Axis/@A6" Type="REAL" />
      <ELEMENT Tag="Cmd/Pos/@X" Type="REAL" />
      <ELEMENT Tag="Cmd/Pos/@Y" Type="REAL" />
      <ELEMENT Tag="Cmd/Pos/@Z" Type="REAL" />
      <ELEMENT Tag="Cmd/Pos/@A" Type="REAL" />
      <ELEMENT Tag="Cmd/Pos/@B" Type="REAL" />
      <ELEMENT Tag="Cmd/Pos/@C" Type="REAL" />
      <ELEMENT Tag="Cmd/Pos/@S" Type="INT" />
      <ELEMENT Tag="Cmd/Pos/@T" Type="INT" />
      <ELEMENT Tag="Cmd" Set_Flag="1" />
    </XML>
  </RECEIVE>
  <SEND>
    <XML>
      <ELEMENT Tag="Ack/@Id" />
      <ELEMENT Tag="Ack/@Status" />
      <ELEMENT Tag="Ack/@Code" />
      <ELEMENT Tag="Ack/@Last" />
      <ELEMENT Tag="Ack/Pos/@X" />
      <ELEMENT Tag="Ack/Pos/@Y" />
      <ELEMENT Tag="Ack/Pos/@Z" />
      <ELEMENT Tag="Ack/Pos/@A" />
      <ELEMENT Tag="Ack/Pos/@B" />
      <ELEMENT Tag="Ack/Pos/@C" />
      <ELEMENT Tag="Ack/Pos/@S" />
      <ELEMENT Tag="Ack/Pos/@T" />
      <ELEMENT Tag="Ack/Axis/@A1" />
      <ELEMENT Tag="Ack/Axis/@A2" />
      <ELEMENT Tag="Ack/Axis/@A3" />
      <ELEMENT Tag="Ack/Axis/@A4" />
      <ELEMENT Tag="Ack/Axis/@A5" />
      <ELEMENT Tag="Ack/Axis/@A6" />
      <ELEMENT Tag="Ack/Msg" />
    </XML>
  </SEND>
</ETHERNETKRL>
